# PPO walking policy for Rough-Unitree-Go2 (Table 3): the Flat-Go2 settings on the paper's
# rough ground (heights U[0.005, 0.025] m in 0.005 m steps, Section 4.1; the same seeded
# heightfield as D(0), R and tracking: tkoop.robots.terrain, terrain_seed 0). Blind policy
# (no height scan: the paper's state has none either).
defaults:
  - flat-go2
  - _self_
env:
  terrain: rough
# The flat policy on this ground (python recipes/ppo/evaluate.py --terrain rough): survival
# 0.73 over 500 steps on 256 commands, v_x MAE 0.084 m/s (flat: 1.0, 0.043). Two fine-tunes
# of it failed (kept in runs/ppo/rough-go2-attempt{1,2}, docs/recipes/ppo.md): the first
# update with the fresh critic moved the policy by KL 1.14 and tracking drifted 0.88 -> 0.61
# by iteration 110; with 20 iterations of critic warm-up the actor held until its first
# update at lr 1e-3 (tracking 0.71), then drifted 0.88 -> 0.83 by iteration 49. So this
# policy is trained from scratch on rough ground with the Flat-Go2 settings and budget
# (12M steps, as the flat Go2 and A1 policies), decided before the run: if it misses the
# issue's bar (survival >= 0.98, v_x MAE <= 0.1 m/s on rough ground) the budget doubles.
# At 12M it missed the bar (evaluate.py --terrain rough: survival 0.992, v_x MAE 0.203 m/s;
# flat: 1.0, 0.144), so the run went on, resumed, to 24M, where it meets the bar: survival 1.0,
# v_x MAE 0.051 m/s on rough ground (flat: 1.0, 0.044; checkpoints/ppo/rough-go2/README.md).
init_from: null
loss:
  critic_warmup_iterations: 0
collector:
  total_frames: 24_000_000
logger:
  group: ppo-rough-go2
  exp_name: ppo-rough-go2
checkpoint:
  dir: runs/ppo/rough-go2
