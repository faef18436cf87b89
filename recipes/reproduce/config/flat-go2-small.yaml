# Flat-Unitree-Go2 at a small scale (the README's main job): Algorithm 1 with one increment,
# its T(0), DKUC and the replay row, plain protocol, within 15 minutes on 2 CPU cores from
# the committed walking policy, install included (measured on a fresh clone: 859 s; 901 s
# with a larger clip, 983 s with the 2 m/s push protocol as well, which the CPU scale has).
# The CPU scale's method, model sizes (n(0) = 384, delta_n = 100, H = 16), controller and
# the authors' epochs (50 for T(0) and DKUC, 40 for T(1)); fewer counts, chosen so that D_incre
# weighs in D(1) about as it does at the CPU scale (there about a third; here, measured, 41 %):
# D(0) 512 x 100 steps [CPU scale 4096], R 384 references [1024]: 128 held out for
# evaluation [512], 256 feeding D_incre from offset 0 [512 from offsets 0 and 150]; one
# increment [two]. Chosen by the main-job pilot (lab/pilots/main-job/plan.md) under a rule
# fixed before it ran; the former small scale (D(0) 2048, 128 increment references, epochs
# 24/19) lowered the increment-window T_sur (179.6 -> 163.5), so Ours was its T(0).
defaults:
  - flat-go2
  - _self_
scale: small
out_dir: results/${suite}/${scale}
datasets:
  config_name: flat-go2
  out_dir: data/${suite}/${scale}
  overrides: [initial.num_trajectories=512, references.num_trajectories=384,
              references.num_envs=384, scale=small]
rows: [incremental, incremental_t0, dkuc]
reference_rows: [replay]
protocols: [0.0]
eval_references: 128
increment_offsets: [0]
algorithm:
  max_iterations: 1
train:
  epochs: [50, 40]           # the authors' Go2 schedule (the CPU scale's 50/40/30)
clip:
  references: 1              # the first held-out reference, Ours beside DKUC and replay,
  width: 240                 # smaller and at 16.7 frames/s for the 15-minute budget (the
  height: 180                # measured 901 s had 320 x 240 at stride 2: its clip 72 s); a
  stride: 3                  # larger one from its states: recipes/tracking/render.py
