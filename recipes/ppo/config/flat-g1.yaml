# PPO walking policy for Flat-Unitree-G1 (23 DoF) (Table 3), with the sample-efficiency measures of
# docs/references.md, "legged_gym and unitree_rl_gym" (unitree_rl_gym's G1): the actor drives
# the 12 leg joints (waist and arms held by the PD at q0; the applied 23-joint target
# vector is what the datasets record), a gait clock (period 0.8 s, legs half a period
# apart, sin/cos in the observation) with unitree_rl_gym's contact (+0.18) and swing-height
# (-20, 0.08 m) rewards, and the flat-go2 velocity-tracking terms. Gains: IsaacLab's G1_CFG
# (spec g1_isaaclab: hip yaw/roll 150, hip pitch/knee/waist 200, ankle 20, arms 40), taken
# by the gains pilots (lab/checkpoints/ppo/flat-g1/HISTORY.md: at 3M steps fall
# rate 0.00074 a step against the stiff g1's 0.0064, tracking 0.755 against 0.659). The
# suite's policy (checkpoints/ppo/flat-g1/policy.pt) is this config's run continued to 80M
# steps with the KL fix (flat-g1-kl, judged once at 80M; the README there has the history).
defaults:
  - flat-go2
  - _self_
env:
  command_curriculum:          # legged_gym's curriculum (threshold 0.8 of the tracking term):
    start: 0.3                 # +-0.3 m/s forward, +-0.15 sideways at first, +10 % of the
    step: 0.1                  # final range after each iteration that tracks above 0.8
    threshold: 0.8
  robot: g1_isaaclab           # the gains pilots' choice (the stiff spec: g1)
  gait:
    period_s: 0.8
    offset: 0.5
    stance_share: 0.55
    swing_height: 0.08
  reward:
    weights:
      track_lin_vel_xy_exp: 1.0
      track_ang_vel_z_exp: 0.5
      lin_vel_z_l2: -2.0
      ang_vel_xy_l2: -0.05
      flat_orientation_l2: -1.0      # unitree_rl_gym orientation -1
      dof_torques_l2: -1.0e-5        # legged_gym base
      dof_acc_l2: -2.5e-7
      action_rate_l2: -0.16          # -0.01 on actions / 0.25^2
      pose_deviation_l2: -0.1
      gait_contact: 0.18             # unitree_rl_gym contact
      feet_swing_height_l2: -20.0    # unitree_rl_gym feet_swing_height
policy:
  controlled_joints: [hip, knee, ankle]
loss:
  symmetry:                    # IsaacLab's G1FlatSymmetryPPORunnerCfg: augmentation and a
    augment: true              # mirror loss of 0.1 (IsaacLab's G1 symmetry runner)
    mirror_loss: 0.1
collector:
  total_frames: 50_000_000     # locomotion.md: 50-150M for a humanoid with these measures
logger:
  group: ppo-flat-g1
  exp_name: ppo-flat-g1
checkpoint:
  dir: runs/ppo/flat-g1
