# Why every Flat-G1 robot falls under the Koopman MPC while its joints keep following their
# targets (T(1) on the 1024 increment windows: T_sur 179.3, every robot fell, T_sur_or_fall
# 63.6; docs/diagnosis/humanoid-mpc.md). Fixed on 2026-12-21 before the
# reproduction's replay and ppo rows were read: one change per row, the same 256 increment
# windows and the held-out references, plain protocol. Two questions:
# 1. Is it the protocol? The open-loop reference actions (replay) and the walking policy
#    that made the references (ppo, closed loop, its own gait clock) on the same starts.
# 2. Is it R-hat's noise? Each controller again on the clean R, started on R's own state
#    (tracking.reference_key=state; a diagnostic, not the paper's protocol).
# Read: fell and T_sur_or_fall beside T_sur (the paper's joint criterion cannot see a fall).
reproduce_config: flat-g1
reproduce_overrides: [seed=0]
out_dir: results/diagnosis/flat-g1/cpu-seed0
protocols: [0.0]
increment_windows: 256
only: null
threads: 1
rows:
  t1:                           # the chain's T(1) (n = 322) under this table's sets
    model: incremental/models/T1.pt
  t1_clean_reference:
    model: incremental/models/T1.pt
    overrides: {tracking.reference_key: state}
  replay:
    controller: replay
  replay_clean_reference:
    controller: replay
    overrides: {tracking.reference_key: state}
  ppo:
    controller: ppo
  ppo_clean_reference:
    controller: ppo
    overrides: {tracking.reference_key: state}
hydra:
  run:
    dir: ${out_dir}/hydra
