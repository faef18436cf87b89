# Flat-Unitree-Go2 at a small scale (the README's main job): Algorithm 1 with one increment,
# its T(0), DKUC and the replay row, plain protocol and the strongest push, in about
# 12 minutes on 2 CPU cores from the committed walking policy (plus the install).
# Counts: D(0) 2048 x 100 steps, R 256 references (128 held out for evaluation, 128 feeding
# D_incre), J = 24 then 19 epochs (the CPU scale's former schedule, kept here for the
# 15-minute budget; the CPU scale now runs the authors' 50/40/30), one increment. The method,
# model sizes (n(0) = 384, delta_n = 100, H = 16) and controller are those of the CPU scale
# (flat-go2.yaml).
defaults:
  - flat-go2
  - _self_
scale: small
out_dir: results/${suite}/${scale}
datasets:
  config_name: flat-go2
  out_dir: data/${suite}/${scale}
  overrides: [initial.num_trajectories=2048, references.num_trajectories=256,
              references.num_envs=256, scale=small]
rows: [incremental, incremental_t0, dkuc]
reference_rows: [replay]
protocols: [0.0, 2.0]
eval_references: 128
increment_offsets: [0]
algorithm:
  max_iterations: 1
train:
  epochs: [24, 19, 14]       # not the CPU scale's 50/40/30: the main job's time budget
