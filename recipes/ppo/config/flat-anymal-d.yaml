# PPO walking policy for Flat-ANYmal-D (Table 3). IsaacLab's ANYmal flat overrides
# (docs/references.md, "IsaacLab's velocity task"): flat_orientation -5.0, torques -2.5e-5, entropy 0.005,
# the base action scale 0.5. Departure: the paper's simulator drives ANYmal with an LSTM
# actuator net; here the spec's PD (kp 80, kd 2, legged_gym's ANYmal-C gains) does, and
# action_rate keeps Go2's weight on joint targets (-0.01 on actions / 0.25^2 scaled to 0.5).
defaults:
  - flat-go2
  - _self_
env:
  robot: anymal_d
  reward:
    weights:
      flat_orientation_l2: -5.0
      dof_torques_l2: -2.5e-5
      action_rate_l2: -0.04    # IsaacLab's -0.01 on actions / 0.5^2 on joint targets
    clip_nonnegative: true     # Two starts failed, kept in
                               # lab/checkpoints/ppo/flat-anymal-d/failed-starts/: (1) with this clip at 0
                               # (legged_gym) ANYmal's random 0.5 rad targets cost dof_acc 0.65
                               # and ang_vel_xy 0.51 a step (Go2: 0.02, 0.06) against 0.45 of
                               # tracking, so the reward was ~0 (3e-5 a step) and tracking
                               # stayed at 0.30 over 30 iterations; (2) unclipped (IsaacLab's
                               # sum, no termination penalty) the robots learned to fall: fall
                               # rate 0.004 -> 0.17 a step in 20 iterations. Fixed by the
                               # smaller initial noise below (an A/B planned before it ran, README)
policy:
  action_scale: 0.5            # IsaacLab base JointPositionActionCfg
  init_std: 0.5                # ours (IsaacLab 1.0): targets' std 0.25 rad at the start, as
                               # Go2's; at 0.5 rad the clipped reward was 0 (lab/checkpoints/
                               # ppo/flat-anymal-d/HISTORY.md: A/B of 0.5 vs 0.25 on 60 iterations)
loss:
  entropy_coeff: 0.005         # IsaacLab AnymalDFlatPPORunnerCfg
logger:
  group: ppo-flat-anymal-d
  exp_name: ppo-flat-anymal-d
checkpoint:
  dir: runs/ppo/flat-anymal-d
