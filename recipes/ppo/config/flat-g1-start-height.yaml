# Flat-G1 walking policy that survives R-hat's starting states, second arm: the start-noise
# fine-tune (flat-g1-start-noise.yaml, judged at 12M: 6.4 % [4.6, 8.9] of R-hat's starts
# fell, bar 6 %) continued with one change, R-hat's amplitude on the root height at reset.
#
# Why: of the falls left at 12M, robots whose R-hat start put the base more than 2.5 cm
# low fell 16.7 % [11.2, 24.1] of the time, those within 2.5 cm 2.0 % [0.8, 4.5]
# (lab/checkpoints/ppo/flat-g1/start-noise-12M/falls-rhat-12M.json); the joint noise at
# reset never moved the base height. So every reset now also moves the root height by
# U(-0.05, 0.05) m (below the standing height the feet start in the floor, as from R-hat).
#
# The run resumes the 12M training state (actor, critic, optimiser, rate, rng) for 6M more
# steps. Rule fixed before the run, judged once at 18M, whatever the learning curve shows:
#   1. R-hat's starts: the walking policy's fall share over the same 512 increment windows
#      (python lab/scripts/diagnose_humanoid_falls.py --config flat-g1 --controller ppo
#       --robots 512 policy=<this run's policy.pt>) <= 6 %;
#   2. the walking bar still met (recipes/ppo/evaluate.py: survival >= 0.95, v_x MAE
#      <= 0.25 m/s on flat ground, 256 robots, 500 steps).
# Both met: it becomes the suite's policy candidate for the G1 rebuild. Otherwise the
# result is recorded and the rule ends here.
# Result at 18M (64 min of one core; lab/checkpoints/ppo/flat-g1/start-height-18M/, policy
# SHA-256 67c3a878221822aa...): (1) met, 5.7 % [4.0, 8.0] fell from R-hat's starts (12M:
# 6.4 %); robots started > 2.5 cm low 11.9 % [7.3, 18.7] (12M: 16.7 %). (2) missed as the
# rule measured it: survival 0.938 [0.901, 0.961], v_x MAE 0.107 m/s. evaluate.py started
# each policy from its own training resets, so this figure includes the +-5 cm start
# heights the run trained on (the 80M policy's evaluation had none); from the standing
# pose (--start standing, added after this result, a diagnostic) it survives 1.000
# [0.985, 1.000], v_x MAE 0.087 (the 12M policy: 0.992, 0.071). By the rule: not met.
defaults:
  - flat-g1-start-noise
  - _self_
env:
  reset:
    joint_pos_noise: 0.05      # [rad] as before, every joint
    base_height_noise: 0.05    # [m] R-hat's amplitude on the root height
checkpoint:
  resume_from: lab/checkpoints/ppo/flat-g1/start-noise-12M/last.pt
  dir: runs/ppo/flat-g1-start-height
collector:
  total_frames: 18_000_000
logger:
  group: ppo-flat-g1-start-height
  exp_name: ppo-flat-g1-start-height
