# D(0) and R for flat-anymal-d from its walking policy (Appendix E.2), at Flat-Go2's CPU scale
# (flat-go2.yaml): 4096 x 100-step D(0) trajectories, 1024 references of 500 steps.
defaults:
  - flat-go2
  - _self_
suite: flat-anymal-d
policy: checkpoints/ppo/flat-anymal-d/policy.pt
