# PPO walking policy for Rough-Unitree-G1 (Table 3): the Flat-G1 settings (flat-g1.yaml) on
# the paper's rough ground (heights U[0.005, 0.025] m in 0.005 m steps, the seeded heightfield
# of D(0), R and tracking: tkoop.robots.terrain, terrain_seed 0).
#
# Plan fixed on 2026-12-20 before any iteration ran. The 80M Flat-G1 policy
# (checkpoints/ppo/flat-g1/policy.pt, trained with the KL fix) meets the bar on flat ground
# but not on rough (evaluate.py --terrain rough: survival 0.793 [0.739, 0.838], v_x MAE
# 0.103), so one G1 policy cannot serve both suites. Training from scratch (rough-go2's way
# after its two fine-tunes drifted) would cost another 80M steps, which two cores cannot
# spend, so this policy is fine-tuned from the flat one, with what rough-go2's second
# attempt showed: 20 iterations of critic warm-up (the fresh critic is fit before the actor
# moves), the whole command range from the start (the flat policy ended on it; the
# curriculum would restart at 0.3), the adaptive rate as for Flat-G1 (the flat run ended at
# about 1e-4; the rule brings 1e-3 down within the first update if the KL is high).
# 10M steps, judged once at 10M on the issue's bar on rough ground (survival >= 0.95 over 500
# steps on 256 random commands, v_x MAE <= 0.25 m/s), plus flat ground and --standing:
#
#   python recipes/ppo/train.py --config-name rough-g1 threads=1 hydra.run.dir=runs/ppo/rough-g1/hydra
#   python recipes/ppo/evaluate.py --checkpoint runs/ppo/rough-g1/policy.pt --terrain rough
#
# If it misses the bar on rough ground, the run resumes to 20M (rough-go2's rule) and is
# judged again once there.
# Result: it met the bar at 10M, survival 0.973 [0.945, 0.987] on rough ground,
# v_x MAE 0.112 [0.105, 0.119] m/s: checkpoints/ppo/rough-g1/ (policy.pt, evaluation-10M-*.json).
defaults:
  - flat-g1
  - _self_
env:
  terrain: rough
  command_curriculum: null
init_from: checkpoints/ppo/flat-g1/policy.pt
loss:
  critic_warmup_iterations: 20
collector:
  total_frames: 10_000_000
logger:
  group: ppo-rough-g1
  exp_name: ppo-rough-g1
checkpoint:
  dir: runs/ppo/rough-g1
