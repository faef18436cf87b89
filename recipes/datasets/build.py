"""Builds D(0) and the reference repository R (with R-hat) for a suite from a policy.

    python recipes/datasets/build.py                                  # Flat-Go2, CPU scale
    python recipes/datasets/build.py --config-name flat-go2-paper     # the paper's counts
    python recipes/datasets/build.py initial.num_trajectories=512 out_dir=/tmp/d
    python recipes/datasets/build.py collection.backend=process collection.workers=4
    python recipes/datasets/build.py collection.backend=ray \
        'collection.ray_init_config={address: auto}'           # across a Ray cluster

Writes ``<out_dir>/initial`` and ``<out_dir>/references`` (see tkoop.data.dataset) and
prints their sizes as JSON last. An existing dataset is kept (delete it to rebuild).
"""

from __future__ import annotations

import json
import pathlib
import time

import hydra
from omegaconf import DictConfig, OmegaConf

from tkoop.experiment import DatasetsConfig, check_config


def build(cfg: DictConfig, kind: str, actor, policy_cfg: dict, policy_sha: str,
          out: pathlib.Path):
    """D(0) (``kind="initial"``) or R (``"references"``) into ``out / kind``, kept when it
    exists; a :class:`tkoop.data.TrajectoryDataset`."""
    from tkoop.data import DatasetMeta, TrajectoryDataset
    from tkoop.data.collect import add_reference_noise, collect_walking_trajectories
    from tkoop.data.parallel import collect_sharded
    from tkoop.rl.ppo import make_env
    from tkoop.robots import get_robot_spec

    part = cfg[kind]
    path = out / kind
    if (path / "metadata.json").exists():
        print(f"{path} exists: kept")
        return TrajectoryDataset.load(path)
    env_cfg = dict(policy_cfg["env"], num_envs=part.num_envs,
                   max_episode_steps=part.length + 10)
    if cfg.get("terrain"):
        env_cfg["terrain"] = str(cfg.terrain)
    if cfg.get("state_orientation"):  # the recorded state x_t (the policy observes the same)
        env_cfg["state_orientation"] = str(cfg.state_orientation)
    seed = int(cfg.seed) + (0 if kind == "initial" else 1000)
    collection = cfg.get("collection", {"backend": "rollout"})
    if collection["backend"] == "rollout":
        env = make_env(env_cfg, seed=seed, resample_interval_s=None)
        run = collect_walking_trajectories(env, actor, part.num_trajectories, part.length,
                                           exploration=part.exploration)
        env.close()
    else:
        run = collect_sharded(env_cfg, actor, part.num_trajectories, part.length, seed=seed,
                              robots_per_shard=part.num_envs,
                              workers=int(collection["workers"]),
                              backend=collection["backend"], exploration=part.exploration,
                              ray_init_config=collection.get("ray_init_config"))
    spec = get_robot_spec(env_cfg["robot"])
    extra = {}
    if kind == "references":
        run.set("state_noisy", add_reference_noise(run["state"], part.noise, part.noise_seed))
        extra = {"noise": part.noise, "noise_seed": part.noise_seed}
    meta = DatasetMeta(kind=kind, robot=spec.name, terrain=env_cfg.get("terrain", "flat"),
                       state_layout=spec.layout(env_cfg.get("state_orientation")).to_dict(),
                       action_dim=spec.num_joints,
                       scale=cfg.scale, seed=seed, policy_sha256=policy_sha,
                       extra={**extra, "length": part.length, "exploration": part.exploration,
                              "policy": str(cfg.policy),
                              "collection": OmegaConf.to_container(cfg.collection)
                              if "collection" in cfg else {"backend": "rollout"}})
    capacity = run.numel() * int(part.get("capacity_factor", 1))
    dataset = TrajectoryDataset.create(path, meta, run[0, 0], capacity=capacity)
    dataset.extend(run)
    dataset.update_statistics()
    return dataset


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_config(cfg, DatasetsConfig)  # before the policy is loaded or a robot simulated
    import torch

    from tkoop.data import file_sha256
    from tkoop.rl.ppo import load_walking_policy

    torch.set_num_threads(2)
    torch.manual_seed(int(cfg.seed))
    policy_path = pathlib.Path(hydra.utils.to_absolute_path(cfg.policy))
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    actor, blob = load_walking_policy(str(policy_path))
    sha = file_sha256(policy_path)
    result = {"config": OmegaConf.to_container(cfg, resolve=True)}
    for kind in ("initial", "references"):
        start = time.perf_counter()
        dataset = build(cfg, kind, actor, blob["config"], sha, out)
        result[kind] = {**dataset.describe(), "seconds": round(time.perf_counter() - start, 1)}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
