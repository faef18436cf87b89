# Tracks R-hat on Flat-Go2 with each method's MPC (Sections 4.1, 4.3; Table 8, Figure 3),
# plus the two reference rows (replay, ppo), under the plain protocol and the push sweep.
# CPU scale: 64 references (paper: 3000), NNDM with 32 candidates over 8 steps.
suite: flat-go2
scale: cpu
references: data/${suite}/${scale}/references
models: results/koopman/${suite}/${scale}/models
policy: checkpoints/ppo/flat-go2/policy.pt
out_dir: results/tracking/${suite}/${scale}
methods: [incremental, dkrl, dkac, dkuc, nndm]
reference_rows: [replay, ppo]
num_references: 64
protocols: [0.0, 0.5, 1.0, 2.0]   # push kick sizes [m/s]; 0 = plain (noisy start only)
tracking:
  steps: 200                 # T_sur bound (Section 4.1)
  start_index: 20            # the authors' start
  horizon: 16                # H (Table 5)
  push_interval_s: 1.5       # IsaacLab push event
  failure_margin: 10
  seed: 0
  bounds: reference          # reference: each reference's own action range (the authors'
                             # clamp); joint: the joint range (the paper's constraint set U)
mpc:
  Q: 1.0                     # on the normalised state; F = Q (the authors' weights)
  R: 1.0e-3                  # > 0: the Hessian stays positive definite
  S: 0.0                     # action smoothing (not in the paper)
nndm:
  num_candidates: 32
  horizon: 8
  iterations: 1              # random shooting (Nagabandi et al.)
eps_fail: null               # null: Table 4 (0.16 for Flat-Go2)
clip:                        # tracking.mp4: the first references of these rows, side by
  enabled: true              # side, plain and under the strongest push
  rows: [incremental, best_baseline, replay]  # best_baseline: highest plain T_sur
  references: 2
  width: 320                 # pixels per row panel
  height: 240
  stride: 2                  # every 2nd state: 25 frames/s, real time
threads: 2
