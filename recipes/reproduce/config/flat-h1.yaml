# Flat-Unitree-H1 at the CPU scale: Flat-Go2's method, counts and controller (flat-go2.yaml) with the
# paper's values for it: n(0) = 214, H = 24, NNDM hidden 256, l_D(0) = 100 (Table 5),
# eps_fail from Table 4 (the robot spec). Paper (Table 10): Ours T_sur 193.3.
# The MPC controls every joint target, the PD-held ones included (their box is the
# reference's own, a point).
defaults:
  - flat-go2
  - _self_
suite: flat-h1
# Fall-aware settings chosen by the Flat-H1 balance pilot (docs/diagnosis/humanoid-mpc.md,
# "Flat-H1 pilot"), not the paper's: its gravity block in the state (the paper's humanoid
# state has no orientation; it calls it optional), D_incre ending at the first fall (as the
# authors' episodes end at base contact) and TrackConverge on the survival counting falls.
# The committed seed-0 results of this suite were made before them (their metrics.json
# says state_orientation null, cut_at_fall false, select_on T_sur), so a call with these
# settings is refused in that out_dir.
state_orientation: gravity
policy: checkpoints/ppo/flat-h1/policy.pt
datasets:
  config_name: flat-h1
  out_dir: data/${suite}/${scale}-gravity  # states with the gravity block
model:
  latent_dim: 214
  nndm_hidden: 256
  state_std_floor: 0.028868  # 0.05 / sqrt(3): the std of R-hat's U(-0.05, 0.05) reference
                             # noise (Section 4.1). Ours, not the paper's (whose IsaacLab
                             # policies drive every joint): with the legs-only policy the
                             # PD-held joints (and base height) vary less in D(0) than that
                             # noise (arm positions 1e-5 to 0.01 rad), and at the former
                             # floor 1e-3 R-hat's starts and references put them 50 normalised
                             # units from D(0)'s range (D(0): 2.5 at the 99th percentile),
                             # the encoder's input far out of distribution; Flat-G1's T(0)
                             # tracked the increment references for 20.2 steps
                             # (docs/diagnosis/humanoid-mpc.md)
tracking:
  cut_at_fall: true
  horizon: 24                 # H (Table 5)
control:
  qp_scaling: jacobi         # the same QP (Eq. 5) solved on the Jacobi-scaled Hessian: the
                             # humanoid MPC's inputs act with very different strengths (Flat-G1
                             # T(0): Hessian conditioned at 1.6e7, plain ADMM left 72 % of the
                             # QPs unconverged after 5000 iterations at 85 s a step for 1024
                             # robots; scaled, with the PD-held joints eliminated: every QP
                             # solved, 66 times faster; docs/diagnosis/humanoid-mpc.md)
algorithm:
  select_on: T_sur_or_fall
