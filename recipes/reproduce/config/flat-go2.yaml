# Flat-Unitree-Go2, CPU scale: the whole suite (five methods, two ablations, the replay and
# ppo rows, plain protocol and push sweep). Wall time: at J = 50/40/30 Algorithm 1's chain
# alone took 75-86 min a seed at one thread beside another job (its three models with their
# tracking), so the whole suite is estimated at 3-4 h a seed on 2 cores (the issue's 90
# minutes are not met; at the former 24/19/14 it was 100-110 min alone,
# lab/results/flat-go2/archive/cpu-epochs-24-19-14/README.md).
# Paper numbers kept: n(0) = 384, delta_n = 100, H = 16, gamma 0.99, alpha 0.1, lr 1e-3,
# Adam + cosine, ResNet 256 x 3, 5 DKRL clusters, eps_fail 0.16, 200 tracking steps.
# Shrunk counts (paper in brackets): D(0) 4096 x 100 steps [6e4 trajectories],
# R 1024 references, 512 held out [3000], J(j) = 50/40/30 epochs [paper 100; the authors'
# Go2 code 50/40/30], at most 2 increments [until TrackConverge].
suite: flat-go2
scale: cpu
seed: 0
policy: checkpoints/ppo/flat-go2/policy.pt
out_dir: results/${suite}/${scale}/seed${seed}
runs_dir: ${out_dir}/runs    # models, D_incre, tracking caches (another recipe may share them)
datasets:
  config_name: flat-go2      # recipes/datasets/config/<name>.yaml
  out_dir: data/${suite}/${scale}
  overrides: []
rows: [incremental, incremental_t0, incremental_all, no_data_increment, no_dim_increment,
       dkrl, dkac, dkuc, nndm]
  # incremental: Algorithm 1 (TrackConverge on its chain); incremental_t0: its T(0);
  # incremental_all: its last iteration (no TrackConverge, a diagnostic); ablations: their
  # last iteration, so Table 2 compares equal iteration counts (iterations.md: all of them)
reference_rows: [replay, ppo]
protocols: [0.0, 1.0, 2.0]   # push kick sizes [m/s]; 0 = plain (noisy start only); the
                             # paper has no push protocol (ours; 0.5 m/s also works)
held_out: 0.1                # share of D(0) trajectories kept for E_pre(k)
ks: [1, 3, 6, 9, 12, 15]     # Section 4.2
eval_references: 512         # held out of R: evaluation only, never in D_incre
increment_references: null   # null: all other references feed D_incre
increment_offsets: [0, 150]  # each increment reference tracked from start 20 and 170
track_increment_refs: needed # needed: the increment refs are tracked where Algorithm 1 reads
                             # them (D_incre; TrackConverge on Ours' chain); all: every row
                             # and every chain's last iteration too (about 10 min more a seed)
eps_fail: null               # null: Table 4
state_orientation: null      # the state's orientation block (datasets and tracking): null:
                             # the paper's (quaternion for quadrupeds, none for humanoids);
                             # gravity: the base-frame gravity vector (tilt); quat | none
normalization: current       # current: each T(j) on D(j)'s state statistics (authors' code);
                             # initial: D(0)'s for every T(j) (a fixed MPC cost)
algorithm:
  latent_increment: 100      # delta_n (Appendix E.3)
  max_iterations: 2          # increments after T(0); the paper: until TrackConverge
  min_improvement: 0.0       # TrackConverge: stop when T_sur does not grow
  patience: 1                # non-improving iterations before TrackConverge (paper: 1)
  select_on: T_sur           # the increment survival TrackConverge reads: T_sur (the paper's
                             # joint criterion) | T_sur_or_fall (a fall ends a run too)
  stop_at_convergence: false # false: every chain runs max_iterations and TrackConverge picks
                             # Ours' model afterwards (same selection, and the ablations and
                             # incremental_all see every iteration); true: Ours' chain stops
                             # at TrackConverge and the ablations run as many iterations
model:
  latent_dim: 384            # n(0) (Table 5)
  hidden: 256
  blocks: 3
  nndm_hidden: 256
  gamma: 0.99
  alpha: 0.1
  dkrl_clusters: 5
  loss_variant: paper        # paper (Eq. 6) | released (the authors' train.py)
  state_std_floor: 1.0e-3    # the least state std the normaliser divides by (data units; a
                             # PD-held joint's std is near 1e-5 rad): binds on no quadruped
                             # dimension; the humanoid configs raise it to R-hat's noise std
train:
  epochs: [50, 40, 30]       # J(j) per iteration, the last repeating; halved on collapse.
                             # The authors' Go2 schedule 50/40/30/30 (their J(j) falls as D(j)
                             # grows). Was 24/19/14 (x 0.48) until the planned rerun
                             # (docs/diagnosis/flat-go2.md): Ours 188.8 -> 199.0 mean T_sur
                             # over seeds 0-2, E_pre(1) 0.21 -> 0.18 in each, the change the
                             # rule fixed before the run asked for
  replay_weighting: window   # window: every transition of D(j) equally likely (the authors'
                             # loader, D_incre stored as windows); trajectory: TorchRL's
                             # SliceSampler (a D_incre run of 200 steps weighs as one of 100)
  batch_size: 100
  lr: 1.0e-3
  seed: ${seed}
  max_retries: 3
  device: cpu                # cpu | cuda | auto: the world models' training (the MPC follows
                             # the model's device; the simulation stays on the CPU)
tracking:
  steps: 200                 # T_sur bound (Section 4.1)
  start_index: 20            # the authors' start
  horizon: 16                # H (Table 5)
  push_interval_s: 1.5       # IsaacLab push event
  failure_margin: 10         # states kept in D_incre after a robot's first failing state
  cut_at_fall: false         # true: D_incre also ends failure_margin states after the first
                             # fall (base low or tilted past 60 deg; the authors' episodes end
                             # at base contact); false: the joint criterion alone
  seed: ${seed}
  bounds: reference          # MPC box. reference: each reference's own action range, within
                             # the joint range (the authors' clamp); joint: the joint range
                             # (the paper's constraint set U)
  reference_key: state_noisy # tracked: R-hat (paper); state: the clean R (a diagnostic)
tracking_shards:             # tracking over workers (tkoop.sharded_tracking): shards of
  references_per_shard: null # references, each in its own env, kicks seeded seed + k; null:
  workers: 1                 # one batch of all references (the results here). Another
  backend: direct            # shard size is another stream; direct | process | ray give
  threads: 1                 # the same numbers bit for bit (torch threads per shard)
  devices: null              # shard k's model on devices[k % len], e.g. [cuda:0, cuda:1]
  ray_init_config: {}
control:
  Q: 1.0                     # on the normalised state; F = Q (the authors' weights)
  state_weights: null        # {block: weight} times Q, e.g. {base_height: 10, base_gravity:
                             # 10} (tkoop.robots.StateLayout blocks); null: Q = I (the paper)
  held_joint_weight: null    # weight on the PD-held joints' position and velocity (those
                             # D(0)'s policy never moved); null: as the other joints
  R: 1.0e-3                  # > 0: the Hessian stays positive definite (authors: 0)
  S: 0.0                     # action smoothing sum ||u_j - u_j-1||^2 (paper / authors: none)
  nndm_candidates: 32        # random shooting (Nagabandi et al.)
  nndm_horizon: 8
  nndm_iterations: 1
  qp_scaling: none           # the box-QP solver iterates on the Hessian itself (jacobi: on
                             # D H D, D = diag(H)^-1/2; the same QP, the humanoids' setting)
mpc_learning:                # rows incremental_learned_cost / incremental_control_aware:
  steps: 300                 # Ours' model with the MPC cost learned, or the model fine-tuned
  batch_size: 256            # (with Eq. 6 alongside), so that the MPC's first action
  lr_cost: 0.05              # imitates the increment references' recorded actions
  lr_model: 1.0e-4           # (tkoop.control.learning; not in the paper)
  kstep_weight: 1.0          # Eq. 6 on D(j) slices while the model learns
  learn_encoder: false       # control_aware: A and B only (true: the lifting network too)
  demo_stride: 4             # every 4th step of each increment reference window
  initial_S: 1.0e-3          # learned_cost: the smoothing weight starts here (S > 0)
  dagger_rounds: 2           # rows *_dagger: rounds of tracking the increment references with
                             # the MPC learned so far, its visited states labelled by the
                             # walking policy (`policy`) and added to the demonstrations
clip:                        # tracking.mp4 (+ tracking_frame.png, clip_states.pt) next to
  enabled: true              # the tables: the first held-out references, plain and under
  rows: [incremental, best_baseline, replay]  # the strongest push, rows side by side
  references: 2              # (best_baseline: the baseline with the highest plain T_sur)
  width: 320                 # pixels per row panel
  height: 240
  stride: 2                  # every 2nd state: 25 frames/s, played in real time
wandb:
  enabled: false             # true: one run per (suite, method, seed), grouped per suite
  project: tkoop
  mode: offline
progress: true
threads: 2
hydra:
  run:
    dir: ${out_dir}/hydra
