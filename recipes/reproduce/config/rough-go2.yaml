# Rough-Unitree-Go2 at the CPU scale: Flat-Go2's method, counts and controller
# (flat-go2.yaml) on the paper's rough ground, with its values: n(0) = 535, H = 16, NNDM
# hidden 512, l_D(0) = 200 (Table 5), eps_fail 0.12 (Table 4, from the robot spec).
# Paper (Table 9): Ours T_sur 173.3.
defaults:
  - flat-go2
  - _self_
suite: rough-go2
policy: checkpoints/ppo/rough-go2/policy.pt
datasets:
  config_name: rough-go2
model:
  latent_dim: 535
  nndm_hidden: 512
