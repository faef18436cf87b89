env:
  robot: h1_isaaclab
  terrain: flat
  num_envs: 512
  seed: 0
  max_episode_steps: 1000
  command:
    lin_vel_x:
    - -1.0
    - 1.0
    lin_vel_y:
    - -0.5
    - 0.5
    heading_command: true
    standing_fraction: 0.05
    resample_interval_s: 10.0
  command_curriculum:
    start: 0.3
    step: 0.1
    threshold: 0.8
  reward:
    weights:
      track_lin_vel_xy_exp: 1.0
      track_ang_vel_z_exp: 0.5
      lin_vel_z_l2: -2.0
      ang_vel_xy_l2: -0.05
      flat_orientation_l2: -1.0
      dof_torques_l2: -1.0e-05
      dof_acc_l2: -2.5e-07
      action_rate_l2: -0.16
      pose_deviation_l2: -0.1
      gait_contact: 0.18
      feet_swing_height_l2: -20.0
    clip_nonnegative: true
  gait:
    period_s: 0.8
    offset: 0.5
    stance_share: 0.55
    swing_height: 0.08
collector:
  steps_per_env: 24
  total_frames: 3000000
policy:
  hidden:
  - 128
  - 128
  - 128
  action_scale: 0.25
  init_std: 1.0
  controlled_joints:
  - hip
  - knee
  - ankle
loss:
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.01
  critic_coeff: 1.0
  epochs: 5
  minibatches: 4
  max_grad_norm: 1.0
  critic_warmup_iterations: 0
  symmetry:
    augment: true
    mirror_loss: 0.1
optim:
  lr: 0.001
  desired_kl: 0.01
  lr_min: 1.0e-05
  lr_max: 0.01
logger:
  backend: csv
  project: tkoop
  group: ppo-flat-h1
  exp_name: ppo-flat-h1-isaaclab
checkpoint:
  dir: runs/ppo/flat-h1-isaaclab
  interval: 10
  resume: true
  resume_from: null
init_from: null
threads: 1
