# PPO walking policy for Rough-Unitree-Go2 (Table 3): the Flat-Go2 settings on the paper's
# rough ground (heights U[0.005, 0.025] m in 0.005 m steps, Section 4.1; the same seeded
# heightfield as D(0), R and tracking: tkoop.robots.terrain, terrain_seed 0). Blind policy
# (no height scan: the paper's state has none either).
defaults:
  - flat-go2
  - _self_
env:
  terrain: rough
# The flat policy on this ground (python recipes/ppo/evaluate.py --terrain rough): survival
# 0.73 over 500 steps on 256 commands, v_x MAE 0.084 m/s (flat: 1.0, 0.043); so it is
# fine-tuned here rather than trained from scratch (12M steps on flat ground).
init_from: checkpoints/ppo/flat-go2/policy.pt
collector:
  total_frames: 4_000_000
logger:
  group: ppo-rough-go2
  exp_name: ppo-rough-go2
checkpoint:
  dir: runs/ppo/rough-go2
