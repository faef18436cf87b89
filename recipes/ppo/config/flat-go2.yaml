# PPO walking policy for Flat-Unitree-Go2: the paper's initial data collector (Section 3.1).
# Settings follow IsaacLab's flat velocity task and its rsl_rl PPO config
# (shared/reference/locomotion.md), at the CPU scale measured in shared/design.md:
# 512 robots x 24 steps per iteration (IsaacLab: 4096 x 24), 12M steps (the prototype
# tracked commands after 9.2M).
env:
  robot: go2
  terrain: flat
  num_envs: 512
  seed: 0
  max_episode_steps: 1000      # 20 s
  command:                     # the paper's Walk task: heading, v_x, v_y (Section 4.1)
    lin_vel_x: [-1.0, 1.0]
    lin_vel_y: [-0.5, 0.5]
    heading_command: true
    standing_fraction: 0.05
    resample_interval_s: 10.0
collector:
  steps_per_env: 24
  total_frames: 12_000_000
policy:
  hidden: [128, 128, 128]
  action_scale: 0.25           # IsaacLab Go2/A1
  init_std: 1.0
loss:
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.01
  critic_coeff: 1.0
  epochs: 5
  minibatches: 4
  max_grad_norm: 1.0
optim:
  lr: 1.0e-3
  desired_kl: 0.01             # rsl_rl adaptive schedule on the analytic Gaussian KL
  lr_min: 1.0e-5
  lr_max: 1.0e-2
logger:
  backend: csv                 # csv | wandb | "" (off)
  project: tkoop
  group: ppo-flat-go2
  exp_name: ppo-flat-go2
checkpoint:
  dir: runs/ppo/flat-go2
  interval: 10                 # iterations
  resume: true
threads: 2                     # torch intra-op threads (the physics pool uses all cores)
