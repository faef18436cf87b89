# Flat-G1's follow-up run, fixed on 2026-12-18 before the 50M-step policy was
# evaluated, and run only if that policy misses the issue's bar (survival >= 0.95 over 500
# steps on 256 random commands, v_x MAE <= 0.25 m/s; recipes/ppo/evaluate.py). The flat-g1
# run plateaued with its command curriculum at 0.6 of the final range from iteration 1193
# on (tracking term about 0.69 against the 0.8 that widens it), while the evaluation draws
# from the whole range (lab/checkpoints/ppo/flat-g1/HISTORY.md). One change: the same run
# continues (its 50M last.pt: actor, critic, optimiser, adaptive lr, rng) for 15M more steps
# on the whole command range (no curriculum). Judged once, at 65M steps, on the same bar:
#
#   python recipes/ppo/train.py --config-name flat-g1-wide threads=1 \
#       checkpoint.resume_from=lab/checkpoints/ppo/flat-g1/resume/last.pt \
#       hydra.run.dir=runs/ppo/flat-g1-wide/hydra
#   python recipes/ppo/evaluate.py --checkpoint runs/ppo/flat-g1-wide/policy.pt [--standing]
defaults:
  - flat-g1
  - _self_
env:
  command_curriculum: null     # v_x in [-1, 1], v_y in [-0.5, 0.5] m/s from the first step
collector:
  total_frames: 65_000_000     # 50M (flat-g1) + 15M, about 2.2 h of one core here
logger:
  exp_name: ppo-flat-g1-wide
checkpoint:
  dir: runs/ppo/flat-g1-wide
