# Flat-ANYmal-D at the CPU scale: Flat-Go2's method, counts and controller (flat-go2.yaml)
# with ANYmal-D's values from the paper: n(0) = 512, H = 16, NNDM hidden 512 (Table 5),
# eps_fail 0.18 (Table 4, from the robot spec). Paper (Table 6): Ours T_sur 193.7.
defaults:
  - flat-go2
  - _self_
suite: flat-anymal-d
policy: checkpoints/ppo/flat-anymal-d/policy.pt
datasets:
  config_name: flat-anymal-d
model:
  latent_dim: 512
  nndm_hidden: 512
