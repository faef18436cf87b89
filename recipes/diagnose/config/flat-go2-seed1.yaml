# Why seed 1's first increment lowers T_sur (T(0) 186.1 -> T(1) 164.1 held out) while seed
# 0's raises it (188.1 -> 197.0): T(0) and T(1) of the seed-1 reproduction retrained on their
# own D(j) with one training setting changed per row. The first question is whether the drop
# is a property of D_incre(1) or of one training run (another training seed: init and
# minibatch order). Plain protocol only (the chain's TrackConverge reads the plain protocol).
reproduce_config: flat-go2
reproduce_overrides: [seed=1]
out_dir: results/diagnosis/flat-go2/cpu-seed1
protocols: [0.0]
increment_windows: 512          # the first windows of the increment set (start 20 of each)
only: null
threads: 2
rows:
  t0:                           # the chain's models under this table's protocol
    model: incremental/models/T0.pt
  t1:
    model: incremental/models/T1.pt
  t1_train_seed:                # same D(1), n = 484, 19 epochs; another training seed
    retrain: {chain: incremental, iteration: 1}
    overrides: {train.seed: 1001}
  t0_train_seed:                # same D(0) split, n = 384, 24 epochs; another training seed
    retrain: {chain: incremental, iteration: 0}
    overrides: {train.seed: 1001}
  t1_initial_normalization:     # T(1) on D(0)'s state statistics (a fixed MPC cost)
    retrain: {chain: incremental, iteration: 1}
    overrides: {normalization: initial}
  t1_trajectory_weighting:      # TorchRL's SliceSampler: D_incre(1) weighs less
    retrain: {chain: incremental, iteration: 1}
    overrides: {train.replay_weighting: trajectory}
  t1_double_epochs:             # J(1) = 38 instead of 19
    retrain: {chain: incremental, iteration: 1}
    overrides: {train.epochs: [24, 38, 14]}
  t0_refit_ls:                  # T(0)'s lift, (A, B) by least squares on 150k D(0) transitions
    model: incremental/models/T0.pt   # (not the paper's method: is (A, B) under-trained?)
    refit: {transitions: 150000, ridge: 1.0e-6}
hydra:
  run:
    dir: ${out_dir}/hydra
