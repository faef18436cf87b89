# PPO walking policy for Flat-Unitree-H1 (Table 3), with the sample-efficiency measures of
# docs/references.md, "legged_gym and unitree_rl_gym" (unitree_rl_gym's H1): the actor drives
# the 10 leg joints (torso and arms held by the PD at q0; the applied 19-joint target
# vector is what the datasets record), a gait clock (period 0.8 s, legs half a period
# apart, sin/cos in the observation) with unitree_rl_gym's contact (+0.18) and swing-height
# (-20, 0.08 m) rewards, and the flat-go2 velocity-tracking terms. Gains: the spec's stiff
# servos (kp 800 legs / 400 torso and arms, Playground), not IsaacLab's (hips 150, knee 200,
# ankle 20): kept by the gains pilot (lab/checkpoints/ppo/flat-h1/HISTORY.md: fall
# rate 0.00028 against h1_isaaclab's 0.0038 a step at 3M steps), resumed from its pilot-stiff/
# to the 50M budget. Result: it met the bar at 50M, survival
# 1.000 [0.985, 1.000], v_x MAE 0.074 [0.071, 0.076] m/s: checkpoints/ppo/flat-h1/.
# Judged once at 50M (fixed 2026-12-20, before the 50M evaluation): the issue's
# bar on flat ground (evaluate.py: survival >= 0.95 over 500 steps on 256 random commands,
# v_x MAE <= 0.25 m/s), plus --standing and --terrain rough. If it misses, the same run
# resumes to 80M (collector.total_frames=80_000_000, checkpoint.resume_from its last.pt: the
# budget Flat-G1 needed) and is judged once again there; a miss at 80M is reported as is.
defaults:
  - flat-go2
  - _self_
env:
  command_curriculum:          # legged_gym's curriculum (threshold 0.8 of the tracking term):
    start: 0.3                 # +-0.3 m/s forward, +-0.15 sideways at first, +10 % of the
    step: 0.1                  # final range after each iteration that tracks above 0.8
    threshold: 0.8
  robot: h1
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
  group: ppo-flat-h1
  exp_name: ppo-flat-h1
checkpoint:
  dir: runs/ppo/flat-h1
