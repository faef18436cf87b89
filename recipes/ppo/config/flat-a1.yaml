# PPO walking policy for Flat-Unitree-A1 (Table 3). IsaacLab's A1 flat task has the same
# rewards, action scale and PPO settings as Go2's (docs/references.md,
# "IsaacLab's velocity task"), so this is flat-go2.yaml with the robot swapped; A1's own gains (kp 25, kd 0.5,
# effort 33.5) and its trunk-contact termination come from the robot spec.
defaults:
  - flat-go2
  - _self_
env:
  robot: a1
logger:
  group: ppo-flat-a1
  exp_name: ppo-flat-a1
checkpoint:
  dir: runs/ppo/flat-a1
