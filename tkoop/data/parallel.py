"""Walking-policy collection over several workers, on TorchRL's collectors.

The collection is cut into **shards**: shard k is ``robots_per_shard`` robots on a fresh
env seeded ``seed + k`` (commands, reset noise), with torch's global RNG seeded the same
inside the worker (the policy's exploration noise), run for ``length + 1`` steps from reset.
A shard's trajectories depend on its seed alone, so one process and W processes produce the
same trajectories, in the same order: shards run in waves of W, and the kept (non-falling)
trajectories are taken in shard order until ``num_trajectories`` are kept.

Backends (``backend``):

- ``"direct"``: one process; each shard is one batch of a :class:`torchrl.collectors.Collector`.
- ``"process"``: a wave of W shards is one batch of a ``Collector(num_collectors=W,
  sync=True)`` (TorchRL's ``MultiSyncCollector``: one worker process per shard).
- ``"ray"``: the same wave on ``Collector(backend="ray")`` (TorchRL's ``RayCollector``;
  ``pip install -e .[distributed]``), which spans machines once ``ray`` is connected to a
  cluster (``ray_init_config``).

This is not the stream of :func:`tkoop.data.collect.collect_walking_trajectories` (one env
whose RNG runs on from round to round), which stays the one-process default of
``recipes/datasets/build.py`` so that datasets built before rebuild bit-identically.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType
from tqdm import tqdm

from tkoop.data.collect import ROW_KEYS
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.options import SHARD_BACKENDS

BACKENDS = SHARD_BACKENDS


class ShardEnvFactory:
    """Picklable ``create_env_fn`` of one shard: seeds torch, then builds the env.

    Seeding torch here (in the process that will run the policy) makes the exploration noise
    a function of the shard's seed, whichever worker runs it.
    """

    def __init__(self, env_cfg: Mapping[str, Any], num_envs: int, seed: int,
                 max_episode_steps: int) -> None:
        self.env_cfg = dict(env_cfg, max_episode_steps=max_episode_steps)
        self.num_envs = num_envs
        self.seed = seed

    def __call__(self):
        from tkoop.rl.ppo import make_env  # the worker imports it

        torch.manual_seed(self.seed)
        return make_env(self.env_cfg, num_envs=self.num_envs, seed=self.seed,
                        resample_interval_s=None)


def _collect_wave(factories: list[ShardEnvFactory], policy: torch.nn.Module, frames: int,
                  exploration: ExplorationType, backend: str,
                  ray_init_config: Mapping[str, Any] | None) -> list[TensorDict]:
    """One batch of ``[robots, length + 1]`` rows per shard, in shard order."""
    if backend == "direct":
        out = []
        for factory in factories:
            collector = Collector(factory, policy, frames_per_batch=frames, total_frames=frames,
                                  exploration_type=exploration)
            out.append(next(iter(collector)))
            collector.shutdown()
        return out
    waves = len(factories)
    kwargs: dict[str, Any] = {"frames_per_batch": frames * waves,
                              "total_frames": frames * waves, "exploration_type": exploration}
    if backend == "process":
        collector = Collector(factories, policy, num_collectors=waves, sync=True,
                              cat_results="stack", **kwargs)
        batch = next(iter(collector))  # [W, robots, length + 1], worker order
        collector.shutdown()
        return list(batch.unbind(0))
    from torchrl.collectors.distributed import RayCollector

    collector = RayCollector(factories, policy, collector_class=Collector, sync=True,
                             num_collectors=waves, frames_per_batch=frames * waves,
                             total_frames=frames * waves,
                             collector_kwargs={"exploration_type": exploration},
                             ray_init_config=dict(ray_init_config or {}))
    batch = next(iter(collector))  # collectors' results concatenated in collector order
    collector.shutdown()
    return list(batch.reshape(waves, -1, batch.shape[-1]).unbind(0))


@torch.no_grad()
def collect_sharded(env_cfg: Mapping[str, Any], policy: torch.nn.Module, num_trajectories: int,
                    length: int, *, seed: int, robots_per_shard: int, workers: int = 1,
                    backend: str = "process", exploration: str = "random",
                    max_shards: int = 1000, ray_init_config: Mapping[str, Any] | None = None,
                    progress: bool = True) -> TensorDict:
    """``[num_trajectories, length + 1]`` rows (x_0..x_L with the action taken at each).

    ``env_cfg`` is the ``env`` block of a PPO config (as :func:`tkoop.rl.ppo.make_env`
    reads it); commands are held per trajectory and episodes run past ``length``.
    """
    if backend not in BACKENDS:
        raise TkoopConfigError(f"unknown collection backend {backend!r}: use one of {BACKENDS}")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise TkoopConfigError("backend 'ray' needs ray: pip install -e '.[distributed]'")
    if workers < 1 or robots_per_shard < 1:
        raise TkoopConfigError(f"workers ({workers}) and robots_per_shard ({robots_per_shard}) "
                               "must be >= 1")
    if backend != "direct" and workers == 1:
        backend = "direct"  # one worker: no process to start
    mode = {"random": ExplorationType.RANDOM,
            "deterministic": ExplorationType.DETERMINISTIC}[exploration]
    frames = robots_per_shard * (length + 1)
    kept: list[TensorDict] = []
    have, shard = 0, 0
    bar = tqdm(total=num_trajectories, desc=f"collect x{workers}", unit="traj",
               disable=not progress)
    while have < num_trajectories and shard < max_shards:
        wave = range(shard, min(shard + workers, max_shards))
        factories = [ShardEnvFactory(env_cfg, robots_per_shard, seed + k, length + 10)
                     for k in wave]
        for run in _collect_wave(factories, policy, frames, mode, backend, ray_init_config):
            if have >= num_trajectories:
                break  # a later shard of the last wave: one process would not have run it
            fell = run["next", "terminated"].any(dim=1).squeeze(-1)
            good = run[~fell].select(*ROW_KEYS)
            kept.append(good)
            have += good.batch_size[0]
            bar.update(min(good.batch_size[0], num_trajectories - bar.n))
        shard = wave.stop
    bar.close()
    if have < num_trajectories:
        raise TkoopDataError(f"only {have} of {num_trajectories} trajectories did not fall in "
                             f"{max_shards} shards: the policy does not walk; retrain it")
    return torch.cat(kept, 0)[:num_trajectories]
