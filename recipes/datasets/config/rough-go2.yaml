# D(0) and R for Rough-Unitree-Go2 from its walking policy (Appendix E.2), on the policy's
# own seeded rough ground. l_D(0) = 200 on rough terrain (Table 5); 2048 trajectories keep
# D(0) at Flat-Go2's CPU-scale size in rows (4096 x 100).
defaults:
  - flat-go2
  - _self_
suite: rough-go2
policy: checkpoints/ppo/rough-go2/policy.pt
initial:
  num_trajectories: 2048
  length: 200                 # l_init on rough ground (Table 5)
