# PPO walking policy for Flat-Unitree-Go2: the paper's initial data collector (Section 3.1).
# Settings follow IsaacLab's flat velocity task and its rsl_rl PPO config
# (docs/references.md, "IsaacLab's velocity task"), at a CPU scale:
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
  command_curriculum: null     # {start, step, threshold}: v_x, v_y ranges start at `start` x
                               # the above and widen by `step` after an iteration whose
                               # velocity-tracking term beats `threshold` (tkoop.rl.curriculum)
  reward:                      # r = max(0, dt * sum_i w_i term_i); terms: tkoop.envs.rewards
    weights:                   # IsaacLab flat Go2 + the design prototype's pose term
      track_lin_vel_xy_exp: 1.0
      track_ang_vel_z_exp: 0.5
      lin_vel_z_l2: -2.0
      ang_vel_xy_l2: -0.05
      flat_orientation_l2: -2.5
      dof_torques_l2: -2.0e-4
      dof_acc_l2: -2.5e-7
      action_rate_l2: -0.16    # on joint targets: IsaacLab's -0.01 on actions / 0.25^2
      pose_deviation_l2: -0.1
    clip_nonnegative: true     # legged_gym's only_positive_rewards
collector:
  steps_per_env: 24
  total_frames: 12_000_000
policy:
  hidden: [128, 128, 128]
  action_scale: 0.25           # IsaacLab Go2/A1
  init_std: 1.0
  controlled_joints: null      # null: the actor drives every joint; a list of name patterns
                               # (e.g. [hip, knee, ankle]): those only, the rest held at q0
loss:
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.01
  critic_coeff: 1.0
  epochs: 5
  minibatches: 4
  max_grad_norm: 1.0
  critic_warmup_iterations: 0  # > 0 (fine-tuning from init_from): that many iterations fit
                               # only the critic (ours; not in rsl_rl)
  symmetry:                    # left-right symmetry (tkoop.rl.symmetry; rsl_rl symmetry_cfg)
    augment: false             # each minibatch with its mirror image
    mirror_loss: 0.0           # weight of (mu(M o) - M mu(o))^2 on the actor's mean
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
  resume_from: null            # a last.pt kept elsewhere, used when dir has none: a run
                               # carried across sittings (checkpoints/ppo/<suite>/resume/)
init_from: null                # a policy.pt to fine-tune from (its actor and observation
                               # statistics; critic and optimiser start fresh); last.pt wins
threads: 2                     # torch intra-op threads and physics threads (cores used)
