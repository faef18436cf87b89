# D(0) and R for Flat-Unitree-Go2 from a walking-policy checkpoint (Appendix E.2).
# Paper scale: 6e4 initial trajectories of 100 steps and 3000 references of 500 steps.
suite: flat-go2
scale: paper
policy: checkpoints/ppo/flat-go2/policy.pt
out_dir: data/${suite}/${scale}
seed: 1
terrain: null                 # null: the walking policy's own terrain
collection:                   # shards of num_envs robots over worker processes (flat-go2.yaml)
  backend: process
  workers: 4
  ray_init_config: {}
initial:
  num_trajectories: 60000
  length: 100                 # l_init (Table 5, flat); slices of H + 1 = 17 are drawn at train time
  num_envs: 512
  exploration: random         # the policy's own Gaussian: more varied postures than its mean
  capacity_factor: 4          # room for D_incre appended in place by Algorithm 1
references:
  num_trajectories: 3000
  length: 500                 # l_R (Table 5)
  num_envs: 256
  exploration: deterministic  # demonstrations: the policy's mean action
  noise: 0.05                 # R-hat = R + U(-0.05, 0.05) (Section 4.3)
  noise_seed: 7
