# Flat-G1's second follow-up, fixed on 2026-12-20 after the 65M judgment and the
# diagnosis in lab/checkpoints/ppo/flat-g1/HISTORY.md ("The pinned learning rate"), before any
# iteration with the fix ran. The adaptive learning rate followed a KL that included the
# mirror images of the augmented minibatches, where it measures the policy's asymmetry
# (0.0234 for the 65M policy with no update at all, above the 2 desired_kl = 0.02 that
# lowers the rate), so the rate sat at lr_min = 1e-5 for 79 % of the 5290 iterations and
# for every one after iteration 2000. One change: the same run (its 65M last.pt, commit
# 304e62c) continues with the KL over the collected rows only (tkoop.rl.ppo.update_kl, as
# rsl_rl does), on the whole command range, for 15M more steps. Judged once, at 80M steps,
# on the issue's bar (survival >= 0.95 over 500 steps on 256 random commands, v_x MAE <= 0.25
# m/s; recipes/ppo/evaluate.py), plus --standing and --terrain rough:
#
#   git show 304e62c:checkpoints/ppo/flat-g1/wide-resume/last.pt > runs/carry/flat-g1-65M-last.pt
#   python recipes/ppo/train.py --config-name flat-g1-kl threads=1 \
#       checkpoint.resume_from=runs/carry/flat-g1-65M-last.pt hydra.run.dir=runs/ppo/flat-g1-kl/hydra
#   python recipes/ppo/evaluate.py --checkpoint runs/ppo/flat-g1-kl/policy.pt
defaults:
  - flat-g1-wide
  - _self_
collector:
  total_frames: 80_000_000     # 65M (flat-g1-wide) + 15M
logger:
  exp_name: ppo-flat-g1-kl
checkpoint:
  dir: runs/ppo/flat-g1-kl
