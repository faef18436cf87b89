# The theorem check of Appendix C.2 on Flat-Unitree-G1 (Figure 7), CPU scale: E_pre against
# the number of samples m at n = 500 and against n at m = 180,000 (the paper's fixed values),
# on the CPU-scale D(0) (recipes/datasets/config/flat-g1.yaml: 4096 trajectories of 100 steps,
# about 365k training transitions). Every point is trained from scratch with Eq. 6 and the
# same number of gradient steps (24 x 200 minibatches of 100 windows; the paper trains 100
# epochs on its own D(0) and does not say how its Figure 7 points were trained).
suite: flat-g1
scale: cpu
seed: 0                      # the order in which training trajectories enter a subset
dataset: data/${suite}/${scale}/initial
out_dir: results/${suite}/${scale}/theorem
held_out: 0.1
ks: [1, 3, 6, 9, 12, 15]
horizon: 16                  # H (Table 5, G1)
fixed_n: 500                 # Figure 7(a)
ms: [11250, 22500, 45000, 90000, 180000, 300000]   # transitions
fixed_m: 180000              # Figure 7(b); null: every training transition
ns: [100, 200, 300, 400, 500]
model:
  latent_dim: 500            # replaced by each point's n
  hidden: 256
  blocks: 3
  nndm_hidden: 256
  gamma: 0.99
  alpha: 0.1
  dkrl_clusters: 5
  loss_variant: paper
  # the normaliser floor is tkoop's default 1e-3 (no state_std_floor key): the Flat-G1
  # reproduction raises it to R-hat's noise std for tracking, which E_pre on held-out D(0)
  # trajectories does not meet (docs/diagnosis/humanoid-mpc.md); this sweep began before
train:
  epochs: 24
  minibatches_per_epoch: 200 # fixed, so every point takes 4800 gradient steps
  batch_size: 100
  lr: 1.0e-3
  seed: 0
  max_retries: 3
  device: cpu
progress: true
threads: 2
hydra:
  run:
    dir: ${out_dir}/hydra
