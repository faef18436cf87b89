"""Reference tracking over several workers: shards of references, each in its own env.

Shard k holds references ``[k S, (k + 1) S)`` (S = ``references_per_shard``) and is tracked
by :func:`tkoop.tracking.track` in a fresh env with a fresh controller, its push kicks and
the sampling MPC's candidates seeded ``seed + k``, at ``threads`` torch threads. A shard's
result depends on its references and k alone, so the backends give the same per-robot
results, bit for bit, in reference order:

- ``"direct"``: the shards one after another in this process;
- ``"process"``: W worker processes on this machine (spawned, so that no torch or MuJoCo
  state is forked);
- ``"ray"``: Ray tasks (``pip install -e .[distributed]``), across machines once ``ray`` is
  connected to a cluster (``ray_init_config``), as TorchRL's ``RayCollector`` runs the
  collection.

:func:`merge_tracking` joins the shards' outputs and recomputes every summary (means and
bootstrap intervals over all robots, the extra shares, the unconverged-QP share) as one
batch of all robots computes it from the same per-robot values.

Sharded tracking is its own stream, not one batch of all references (the CPU-scale
default, ``references_per_shard: null``): the kicks are drawn per batch, and the batched QP
ends its full-precision phase when its slowest row converges, so a reference tracked in a
batch of other references follows the same trajectory only up to the solver's tolerance.
Results of one shard size are comparable with each other, not bitwise with the one-batch
run's.
"""

from __future__ import annotations

import copy
import importlib.util
import multiprocessing
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn
from tqdm import tqdm

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.metrics.tracking import summarize
from tkoop.options import SHARD_BACKENDS
from tkoop.tracking import (
    TrackingConfig,
    TrackingResult,
    make_tracking_env,
    model_controller,
    run_extras,
    track,
)

BACKENDS = SHARD_BACKENDS


@dataclass
class ShardConfig:
    """How tracking is split; ``references_per_shard=None``: one batch (no sharding)."""

    references_per_shard: int | None = None
    workers: int = 1  # shards run at once (process, ray)
    backend: str = "direct"  # direct | process | ray
    threads: int = 1  # torch threads per shard (the same in every backend: same numbers)
    devices: list[str] | None = None  # shard k's model and MPC on devices[k % len]; None:
    # where the model is (e.g. ["cuda:0", "cuda:1"]; with Ray each task gets one GPU of its
    # own and any cuda entry means "its GPU")
    ray_init_config: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if self.backend not in BACKENDS:
            raise TkoopConfigError(f"unknown tracking backend {self.backend!r}: use one of "
                                   f"{BACKENDS}")
        if self.backend == "ray" and importlib.util.find_spec("ray") is None:
            raise TkoopConfigError("tracking backend 'ray' needs ray: pip install -e "
                                   "'.[distributed]'")
        if self.references_per_shard is not None and self.references_per_shard < 1:
            raise TkoopConfigError(f"references_per_shard must be >= 1 or null, got "
                                   f"{self.references_per_shard}")
        if self.workers < 1 or self.threads < 1:
            raise TkoopConfigError(f"workers ({self.workers}) and threads ({self.threads}) "
                                   f"must be >= 1")


@dataclass
class ControllerSpec:
    """What a worker needs to build a shard's controller: a trained model's MPC (``method``
    and ``model``, weights Q, R, S, the sampling MPC's ``nndm`` settings) or a fixed,
    picklable controller (``fixed``: replay, the walking policy), copied per shard."""

    method: str | None = None
    model: nn.Module | None = None
    horizon: int = 16
    Q: float = 1.0
    R: float = 1e-3
    S: float = 0.0
    qp_scaling: str = "none"
    nndm: dict | None = None
    fixed: Callable | None = None

    def build(self, env, seed: int) -> Callable:
        if self.fixed is not None:
            return copy.deepcopy(self.fixed)
        if self.method is None or self.model is None:
            raise TkoopConfigError("a ControllerSpec needs method and model, or fixed")
        return model_controller(self.method, self.model, torch.as_tensor(env.robot.u_min),
                                torch.as_tensor(env.robot.u_max), self.horizon, Q=self.Q,
                                R=self.R, S=self.S, nndm=self.nndm, seed=seed,
                                qp_scaling=self.qp_scaling)


@dataclass
class TrackingShard:
    """One shard's work, sent whole to a worker."""

    index: int
    robot: str
    terrain: str
    env_seed: int
    refs: TensorDict
    cfg: TrackingConfig
    controller: ControllerSpec
    eps_fail: float
    threads: int
    device: str | None = None
    state_orientation: str | None = None  # the state's orientation block (None: the paper's)


def track_shard(shard: TrackingShard) -> TrackingResult:
    """Tracks one shard (what every backend's worker runs)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(shard.threads)
    env = None
    try:
        env = make_tracking_env(shard.robot, shard.refs.batch_size[0], shard.terrain,
                                steps=shard.cfg.steps, seed=shard.env_seed,
                                state_orientation=shard.state_orientation)
        seed = shard.cfg.seed + shard.index
        spec = shard.controller
        if shard.device is not None and spec.model is not None:
            spec = replace(spec, model=copy.deepcopy(spec.model).to(shard.device))
        controller = spec.build(env, seed)
        return track(env, controller, shard.refs, replace(shard.cfg, seed=seed),
                     shard.eps_fail, progress=False)
    finally:
        if env is not None:
            env.close()
        torch.set_num_threads(previous)


def shard_references(refs: TensorDict, references_per_shard: int) -> list[TensorDict]:
    """Copies, not views: a pickled view would carry every reference to each worker."""
    n = refs.batch_size[0]
    return [refs[i:i + references_per_shard].clone()
            for i in range(0, n, references_per_shard)]


_CAT_KEYS = ("data", "valid", "joint_pos", "ref_joint_pos", "reference_mj_state",
             "unstable_at", "fallen_at")


def merge_tracking(outs: Sequence[TrackingResult], steps: int) -> TrackingResult:
    """One :func:`~tkoop.tracking.track` result from the shards' results, in shard order:
    per-robot values and data concatenated, summaries recomputed over all robots."""
    if not outs:
        raise TkoopDataError("no shard outputs to merge")
    per_robot = {k: torch.cat([o.per_robot[k] for o in outs]) for k in outs[0].per_robot}
    counts = [o.qp_counts for o in outs]
    qp_counts = None if any(c is None for c in counts) else \
        (sum(c[0] for c in counts), sum(c[1] for c in counts))
    merged = {k: torch.cat([getattr(o, k) for o in outs]) for k in _CAT_KEYS}
    metrics = {**summarize(per_robot), **run_extras(per_robot["T_sur"], merged["unstable_at"],
                                                    merged["fallen_at"], steps, qp_counts)}
    return TrackingResult(**merged, metrics=metrics, per_robot=per_robot, qp_counts=qp_counts,
                          scene=outs[0].scene)


def _run(shards: list[TrackingShard], config: ShardConfig, progress: bool) -> list[TrackingResult]:
    bar = tqdm(total=sum(s.refs.batch_size[0] for s in shards), unit="ref",
               desc=f"track x{config.workers} ({config.backend})", disable=not progress)
    outs: list[TrackingResult] = []
    if config.backend == "direct" or (config.workers == 1 and config.backend != "ray"):
        for shard in shards:
            outs.append(track_shard(shard))
            bar.update(shard.refs.batch_size[0])
    elif config.backend == "process":
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(config.workers, mp_context=context) as pool:
            for shard, out in zip(shards, pool.map(track_shard, shards)):
                outs.append(out)
                bar.update(shard.refs.batch_size[0])
    else:
        import ray

        if not ray.is_initialized():
            ray.init(**dict(config.ray_init_config))
        gpu = any(s.device is not None and s.device.startswith("cuda") for s in shards)
        if gpu:  # Ray hides the GPUs from a task that asks for none; it sees its own as cuda
            shards = [replace(s, device="cuda") for s in shards]
        remote = ray.remote(num_cpus=config.threads, num_gpus=1 if gpu else 0)(track_shard)
        results: dict[int, TrackingResult] = {}
        pending: dict[Any, int] = {}

        def collect_one() -> None:
            done, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(done[0])
            results[k] = ray.get(done[0])
            bar.update(shards[k].refs.batch_size[0])

        for k, shard in enumerate(shards):  # at most ``workers`` shards in flight
            if len(pending) >= config.workers:
                collect_one()
            pending[remote.remote(shard)] = k
        while pending:
            collect_one()
        outs = [results[k] for k in range(len(shards))]
    bar.close()
    return outs


def track_sharded(robot: str, terrain: str, env_seed: int, controller: ControllerSpec,
                  refs: TensorDict, cfg: TrackingConfig, eps_fail: float,
                  config: ShardConfig, progress: bool = True,
                  state_orientation: str | None = None) -> TrackingResult:
    """Tracks ``refs`` [N, L] in shards of ``config.references_per_shard`` (see the module
    doc); the same output as :func:`~tkoop.tracking.track`. ``state_orientation``: the
    state's orientation block (:class:`tkoop.robots.StateLayout`; None: the paper's)."""
    config.validate()
    cfg.validate()
    size = config.references_per_shard or refs.batch_size[0]
    devices = config.devices or [None]
    shards = [TrackingShard(k, robot, terrain, env_seed, part, cfg, controller, eps_fail,
                            config.threads, devices[k % len(devices)], state_orientation)
              for k, part in enumerate(shard_references(refs, size))]
    return merge_tracking(_run(shards, config, progress), cfg.steps)


def shard_config(values: Mapping[str, Any] | None) -> ShardConfig | None:
    """A :class:`ShardConfig` from a config block (None or ``references_per_shard: null``:
    no sharding)."""
    if not values or values.get("references_per_shard") is None:
        return None
    return ShardConfig(**dict(values))
