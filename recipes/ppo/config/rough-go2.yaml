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
# 0.73 over 500 steps on 256 commands, v_x MAE 0.084 m/s (flat: 1.0, 0.043); so it is
# fine-tuned here rather than trained from scratch (12M steps on flat ground).
# Not yet working (2026-12-15, stopped at iteration 110 of 325): the first update with the
# fresh critic moved the policy by KL 1.14 (the adaptive lr then fell to 1e-5), tracking
# recovered to 0.88 by iteration 11 and then drifted down to 0.61 by iteration 110 (reward
# per step 0.0205 -> 0.0147, falls ~0). Second attempt, with 20 iterations of critic
# warm-up (stopped at iteration 50): the actor held (tracking 0.93-0.90 while only the
# critic trained), but its first update at lr 1e-3 still dropped tracking to 0.71 (lr then
# 1e-5), and from 0.88 at iteration 25 it drifted to 0.83 by 49. Next: start the fine-tune
# at lr_min, and evaluate deterministically every few iterations to tell a drift of the
# policy from the mix of episode phases (an episode is 42 iterations long); else train
# from scratch on rough ground.
init_from: checkpoints/ppo/flat-go2/policy.pt
loss:
  critic_warmup_iterations: 20
collector:
  total_frames: 4_000_000
logger:
  group: ppo-rough-go2
  exp_name: ppo-rough-go2
checkpoint:
  dir: runs/ppo/rough-go2
