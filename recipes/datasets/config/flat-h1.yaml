# D(0) and R for Flat-Unitree-H1 from its walking policy (Appendix E.2), at Flat-Go2's CPU
# scale in rows (4096 x 100 D(0) steps; l_D(0) = 100, Table 5), 1024 references of 500 steps.
defaults:
  - flat-go2
  - _self_
suite: flat-h1
policy: checkpoints/ppo/flat-h1/policy.pt
initial:
  num_trajectories: 4096
  length: 100
