# Flat-Unitree-Go2 at the paper's scale (Tables 3-5): D(0) of 6e4 trajectories, R of 3000
# references, J = 100 epochs, increments until TrackConverge. Sized for the paper's 4 GPUs,
# not for a CPU.
defaults:
  - flat-go2
  - _self_
scale: paper
datasets:
  config_name: flat-go2-paper
  out_dir: data/${suite}/${scale}
  overrides: []
eval_references: 600         # 20 % of R held out for evaluation
increment_offsets: [0]
protocols: [0.0, 0.5, 1.0, 2.0]
algorithm:
  max_iterations: 10
  stop_at_convergence: true  # the paper's loop: stop at TrackConverge
train:
  epochs: 100                # J = 100 (Table 5) for every T(j)
  device: auto               # the world models on CUDA when there is one (docs/scaling.md)
