# PPO walking policy for Rough-Unitree-G1 (Table 3): the Flat-G1 settings (flat-g1.yaml) on
# the paper's rough ground (heights U[0.005, 0.025] m in 0.005 m steps, the seeded heightfield
# of D(0), R and tracking), fine-tuned from the flat G1 policy once it exists (as rough-go2
# from flat-go2). One G1 policy may serve both suites if it meets the bar on rough ground:
# measure with python recipes/ppo/evaluate.py --terrain rough first.
defaults:
  - flat-g1
  - _self_
env:
  terrain: rough
init_from: checkpoints/ppo/flat-g1/policy.pt
collector:
  total_frames: 10_000_000
logger:
  group: ppo-rough-g1
  exp_name: ppo-rough-g1
checkpoint:
  dir: runs/ppo/rough-g1
