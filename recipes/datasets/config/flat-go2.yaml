# D(0) and R for Flat-Unitree-Go2 from a walking-policy checkpoint (Appendix E.2).
# CPU scale: 4096 initial trajectories of 100 steps (paper: 6e4) and 1024 references of
# 500 steps (paper: 3000); see flat-go2-paper.yaml for the paper's counts.
suite: flat-go2
scale: cpu
policy: checkpoints/ppo/flat-go2/policy.pt
out_dir: data/${suite}/${scale}
seed: 1
terrain: null                 # null: the walking policy's own terrain (its env config);
                              # flat | rough: another (e.g. a flat policy's data on rough ground)
state_orientation: null       # the state's orientation block: null: the paper's (quaternion
                              # for quadrupeds, none for humanoids); quat | gravity | none
collection:                   # how the walking policy's rollouts are run
  backend: rollout            # rollout: one env, its RNG running on from round to round (the
                              # datasets so far); direct | process | ray: shards of num_envs
                              # robots, each seeded seed + k, on TorchRL collectors (one process,
                              # a MultiSyncCollector, a RayCollector); the same trajectories
                              # for any number of workers (tkoop.data.parallel)
  workers: 2                  # shards run at once (process, ray)
  ray_init_config: {}         # ray.init kwargs, e.g. {address: auto} to join a cluster
initial:
  num_trajectories: 4096
  length: 100                 # l_init (Table 5, flat); slices of H + 1 = 17 are drawn at train time
  num_envs: 512
  exploration: random         # the policy's own Gaussian: more varied postures than its mean
  capacity_factor: 4          # room for D_incre appended in place by Algorithm 1
references:
  num_trajectories: 1024      # >= 512 held out for evaluation, the rest feed D_incre
  length: 500                 # l_R (Table 5)
  num_envs: 512
  exploration: deterministic  # demonstrations: the policy's mean action
  noise: 0.05                 # R-hat = R + U(-0.05, 0.05) (Section 4.3)
  noise_seed: 7
