# Trains the five world models on the Flat-Go2 D(0) and compares their k-step prediction
# error (Section 4.2, Figure 2). CPU scale: 20 epochs (paper: 100) on the CPU-scale D(0)
# (4096 trajectories of 100 steps; paper: 6e4); all other numbers are Table 5's.
suite: flat-go2
scale: cpu
dataset: data/${suite}/${scale}/initial
out_dir: results/koopman/${suite}/${scale}
methods: [incremental, dkrl, dkac, dkuc, nndm]
horizon: 16                  # H (Table 5; 24 for H1)
held_out: 0.1                # share of D(0) trajectories kept out of training for E_pre(k)
ks: [1, 3, 6, 9, 12, 15]     # Section 4.2
model:
  latent_dim: 384            # n^(0) (Table 5, Flat-Go2)
  hidden: 256
  blocks: 3
  nndm_hidden: 256
  gamma: 0.99
  alpha: 0.1
  dkrl_clusters: 5
  loss_variant: paper        # paper (Eq. 6) | released (the authors' train.py)
train:
  epochs: 20                 # paper: 100
  batch_size: 100
  lr: 1.0e-3
  seed: 0
  max_retries: 3
  device: cpu                # cpu | cuda | auto
logger:
  backend: csv               # csv | wandb | ""
  project: tkoop
threads: 2
