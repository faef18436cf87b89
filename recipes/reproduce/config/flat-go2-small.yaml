# Flat-Unitree-Go2 at a small scale (the README's main job): the same pipeline as
# flat-go2.yaml in about 10 minutes on 2 CPU cores, from the committed walking policy.
# Counts: D(0) 1024 x 100 steps, R 96 references (32 held out), J = 8 epochs, one
# increment. The figures are a smoke-level result, not the CPU-scale reproduction.
defaults:
  - flat-go2
  - _self_
scale: small
datasets:
  config_name: flat-go2
  out_dir: data/${suite}/${scale}
  overrides: [initial.num_trajectories=1024, references.num_trajectories=96,
              references.num_envs=96, scale=small]
eval_references: 32
increment_offsets: [0]
algorithm:
  max_iterations: 1
train:
  epochs: 8
