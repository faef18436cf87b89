# Flat-G1 walking policy that survives R-hat's starting states: the suite's 80M policy
# (checkpoints/ppo/flat-g1/policy.pt) fine-tuned with R-hat's start noise on every joint.
#
# Why: R-hat adds U(-0.05, 0.05) to every state entry (Section 4.3). The legs-only actor
# never saw the 11 PD-held joints (waist yaw, arms) off their targets in training, and
# under that noise the 80M policy falls in 48.8 % [44.5, 53.2] of the first 512 increment
# windows of Flat-G1 (docs/diagnosis/humanoid-mpc.md: noise on the held joints alone
# 47.7 %, on the legs alone 0.2 %). The same noise at every reset, U(-0.05, 0.05) rad on
# all 23 joint positions, lets the actor learn to recover from it.
#
# Fine-tune as rough-g1.yaml does (20 iterations of critic warm-up, the whole command range
# from the start, the adaptive rate), 6M steps. Rule fixed before the run, judged once at
# 6M:
#   1. R-hat's starts: the walking policy's fall share over the same 512 windows
#      (python lab/scripts/diagnose_humanoid_falls.py --config flat-g1 --controller ppo
#       --robots 512 policy=<this run's policy.pt>) <= 6 %, as the Flat-H1 policy's;
#   2. the walking bar still met (recipes/ppo/evaluate.py: survival >= 0.95, v_x MAE
#      <= 0.25 m/s on flat ground, 256 robots, 500 steps).
# If 1 misses and 2 holds, the run resumes to 12M and is judged once again there.
# Result at 6M: (1) missed, 10.2 % [7.8, 13.1] fell (80M policy, rerun beside: 48.8 %);
# (2) held, survival 0.988 [0.966, 0.996], v_x MAE 0.083 m/s. So it resumes to 12M
# (collector.total_frames=12_000_000, from lab/checkpoints/ppo/flat-g1/start-noise/last.pt).
# Result at 12M: (1) missed by 0.4 points, 6.4 % [4.6, 8.9] fell; (2) held, survival 0.977
# [0.950, 0.989], v_x MAE 0.082 m/s. The rule ends here: not met. The falls left are in the
# base height (16.7 % of the robots started > 2.5 cm low), which these resets do not move;
# docs/diagnosis/humanoid-mpc.md, "G1's protocol".
defaults:
  - flat-g1
  - _self_
env:
  command_curriculum: null
  reset:
    joint_pos_noise: 0.05      # [rad] R-hat's amplitude, on every joint
init_from: checkpoints/ppo/flat-g1/policy.pt
loss:
  critic_warmup_iterations: 20
collector:
  total_frames: 6_000_000
logger:
  group: ppo-flat-g1-start-noise
  exp_name: ppo-flat-g1-start-noise
checkpoint:
  dir: runs/ppo/flat-g1-start-noise
