# Flat-Unitree-A1 at the CPU scale: Flat-Go2's method, counts and controller (flat-go2.yaml)
# with A1's values from the paper: n(0) = 384, H = 16 (Table 5), eps_fail 0.16 (Table 4,
# from the robot spec), NNDM hidden 256. Paper (Table 7): Ours T_sur 191.4.
defaults:
  - flat-go2
  - _self_
suite: flat-a1
policy: checkpoints/ppo/flat-a1/policy.pt
datasets:
  config_name: flat-a1
model:
  latent_dim: 384
  nndm_hidden: 256
