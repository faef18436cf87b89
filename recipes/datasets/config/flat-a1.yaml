# D(0) and R for flat-a1 from its walking policy (Appendix E.2), at Flat-Go2's CPU scale
# (flat-go2.yaml): 4096 x 100-step D(0) trajectories, 1024 references of 500 steps.
defaults:
  - flat-go2
  - _self_
suite: flat-a1
policy: checkpoints/ppo/flat-a1/policy.pt
