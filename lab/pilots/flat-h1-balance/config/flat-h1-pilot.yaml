# The Flat-H1 balance pilot's scale: flat-h1.yaml (the CPU scale's method, model sizes,
# controller) on half of D(0), 384 references (128 held out, 256 x 2 offsets = 512
# increment windows, where the arms are judged), epochs 25/20/20, two increments,
# plain protocol only. One arm = this config plus that arm's overrides (arms.md).
defaults:
  - flat-h1
  - _self_
scale: pilot
datasets:
  out_dir: data/${suite}/${scale}
  overrides: [initial.num_trajectories=2048, references.num_trajectories=384,
              references.num_envs=384, scale=pilot]
rows: [incremental, incremental_t0]
reference_rows: [replay, ppo]
protocols: [0.0]
eval_references: 128
increment_offsets: [0, 150]
train:
  epochs: [25, 20, 20]
algorithm:
  max_iterations: 2
clip:
  enabled: false
threads: 1
