# D(0) and R for Rough-Unitree-G1 from its walking policy (Appendix E.2), at Flat-Go2's CPU
# scale in rows (4096 x 100 D(0) steps; l_D(0) = 200, Table 5), 1024 references of 500 steps.
defaults:
  - flat-go2
  - _self_
suite: rough-g1
policy: checkpoints/ppo/rough-g1/policy.pt
initial:
  num_trajectories: 2048
  length: 200
