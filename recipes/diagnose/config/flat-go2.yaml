# Diagnosis of Flat-Go2 at CPU scale (docs/diagnosis/flat-go2.md): one change per row, the
# same references and seeds for all. Settings are chosen on the increment windows; the
# held-out references only report.
reproduce_config: flat-go2      # recipes/reproduce/config/<name>.yaml: datasets, splits, runs
reproduce_overrides: [seed=0]
out_dir: results/diagnosis/flat-go2/cpu
protocols: [0.0, 2.0]           # held-out references: plain and the strongest push
increment_windows: 512          # the first windows of the increment set (start 20 of each)
only: null                      # a list of row names to (re)compute; null: all missing rows
threads: 2
rows:
  # controller side, on the T(0) of the reproduction (24 epochs)
  joint_box:                    # the previous default: box = joint range
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: joint}
  reference_box:                # the authors' clamp as the box (the new default)
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: reference}
  clean_reference:              # track R instead of R-hat: what the reference noise costs
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: reference, tracking.reference_key: state}
  smoothing_0.1:
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: reference, control.S: 0.1}
  smoothing_1:
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: reference, control.S: 1.0}
  smoothing_10:
    model: incremental/models/T0.pt
    overrides: {tracking.bounds: reference, control.S: 10.0}
  # Algorithm 1's T(1) (n = 484, D(1) = D(0) + the T(0) MPC's tracking data) under both boxes
  t1_joint_box:
    model: incremental/models/T1.pt
    overrides: {tracking.bounds: joint}
  t1_reference_box:
    model: incremental/models/T1.pt
    overrides: {tracking.bounds: reference}
  # no model: what the reference box and the PD do alone
  box_center:
    controller: box_center
    overrides: {tracking.bounds: reference}
  replay:
    controller: replay
  # baselines with the same controller
  dkuc_reference_box:
    model: dkuc/models/T0.pt
    method: dkuc
    overrides: {tracking.bounds: reference}
hydra:
  run:
    dir: ${out_dir}/hydra
