# The theorem check on Flat-Go2's CPU-scale D(0) (the paper shows it for G1 only): the same
# sweeps with Go2's n(0) = 384 as the fixed n.
defaults:
  - flat-g1
  - _self_
suite: flat-go2
fixed_n: 384
ns: [100, 200, 300, 384, 500]
