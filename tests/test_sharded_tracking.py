"""Tracking over workers: the backends agree bit for bit, and merging the shards gives the
summary one batch computes from the same robots."""

from __future__ import annotations

import importlib.util
from dataclasses import replace

import pytest
import torch
from _gait import gait_references

from tkoop.errors import TkoopConfigError
from tkoop.models import KoopmanModel
from tkoop.sharded_tracking import (
    ControllerSpec,
    ShardConfig,
    shard_config,
    track_sharded,
)
from tkoop.tracking import TrackingConfig, make_tracking_env, replay_controller, track

CFG = TrackingConfig(steps=20, start_index=2, horizon=4, push_velocity=1.0,
                     push_interval_s=0.1, seed=3)


@pytest.fixture(scope="module")
def refs():
    return gait_references(noise=0.02, n=5, length=40)


@pytest.fixture(scope="module")
def mpc(refs) -> ControllerSpec:
    torch.manual_seed(0)
    states = refs["state"].reshape(-1, 35)
    model = KoopmanModel(35, 12, 48, hidden=16, blocks=1, state_mean=states.mean(0),
                         state_std=states.std(0).clamp_min(1e-3))
    return ControllerSpec(method="incremental", model=model.eval(), horizon=4, R=1e-2)


def _sharded(refs, spec, backend: str, **kw) -> dict:
    config = ShardConfig(references_per_shard=2, workers=2, backend=backend, **kw)
    return track_sharded("go2", "flat", 0, spec, refs, CFG, eps_fail=0.16, config=config,
                         progress=False)


def _assert_identical(a: dict, b: dict) -> None:
    assert a.metrics == b.metrics
    for key in a.per_robot:
        assert torch.equal(a.per_robot[key], b.per_robot[key]), key
    for key in ("data", "valid", "joint_pos", "ref_joint_pos", "reference_mj_state",
                "unstable_at", "fallen_at"):
        assert (getattr(a, key) == getattr(b, key)).all(), key
    assert a.qp_counts == b.qp_counts and a.scene == b.scene


@pytest.fixture(scope="module")
def direct(refs, mpc) -> dict:
    return _sharded(refs, mpc, "direct")


def test_process_workers_track_exactly_as_one_process(refs, mpc, direct) -> None:
    """5 references in shards of 2 (2, 2, 1) on 2 spawned workers, an MPC under pushes:
    every per-robot value, the data and the summary equal the one-process run's."""
    assert direct.data.batch_size == torch.Size([5, 21])
    assert direct.qp_counts[0] == 5 * CFG.steps  # one QP per robot and step, all shards
    _assert_identical(direct, _sharded(refs, mpc, "process"))
    # a model placed per shard (devices) tracks the same on the CPU
    _assert_identical(direct, _sharded(refs, mpc, "direct", devices=["cpu", "cpu"]))


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_ray_tasks_track_exactly_as_one_process(refs, mpc, direct) -> None:
    ray_config = {"num_cpus": 2, "include_dashboard": False, "log_to_driver": False}
    import ray

    try:
        _assert_identical(direct, _sharded(refs, mpc, "ray", ray_init_config=ray_config))
    finally:
        ray.shutdown()


def test_merged_shards_summarise_like_one_batch(refs) -> None:
    """Replay without pushes has no coupling between robots, so the shards' robots are the
    one batch's, and the merged summary (means, bootstrap intervals over all 5 robots, the
    extra shares) is the one batch's to the bit."""
    cfg = TrackingConfig(steps=20, start_index=2, horizon=4, seed=3)
    env = make_tracking_env("go2", 5, steps=20)
    one = track(env, replay_controller, refs, cfg, eps_fail=0.02, progress=False)
    env.close()
    merged = track_sharded("go2", "flat", 0, ControllerSpec(fixed=replay_controller), refs,
                           cfg, 0.02, ShardConfig(references_per_shard=2), progress=False)
    assert 0 < one.metrics["T_sur"] < 20  # a tight eps_fail: some robots fail
    assert one.metrics["T_sur_ci"][0] < one.metrics["T_sur_ci"][1]
    _assert_identical(one, merged)


def test_one_shard_of_every_reference_is_the_one_batch_run(refs, mpc) -> None:
    """Shard 0 is seeded like one batch: with every reference in it, an MPC under pushes
    tracks exactly as :func:`track`, QP counts included."""
    env = make_tracking_env("go2", 5, steps=CFG.steps)
    one = track(env, mpc.build(env, CFG.seed), refs, CFG, eps_fail=0.16, progress=False)
    env.close()
    merged = track_sharded("go2", "flat", 0, mpc, refs, CFG, 0.16,
                           ShardConfig(references_per_shard=8), progress=False)
    assert one.qp_counts == (5 * CFG.steps, 0)
    _assert_identical(one, merged)


def test_kicks_are_drawn_per_shard(refs) -> None:
    """Shard k is its references tracked alone with the kicks seeded seed + k (replay: no
    coupling between robots but the kicks), so a shard size is its own stream."""
    fixed = ControllerSpec(fixed=replay_controller)
    sharded = track_sharded("go2", "flat", 0, fixed, refs, CFG, 0.16,
                            ShardConfig(references_per_shard=2), progress=False)
    env = make_tracking_env("go2", 2, steps=CFG.steps)
    alone = track(env, replay_controller, refs[2:4], replace(CFG, seed=CFG.seed + 1),
                  eps_fail=0.16, progress=False)
    env.close()
    assert torch.equal(sharded.data["state"][2:4], alone.data["state"])
    one = track_sharded("go2", "flat", 0, fixed, refs, CFG, 0.16,
                        ShardConfig(references_per_shard=5), progress=False)
    assert not torch.equal(one.data["state"][2:4], alone.data["state"])


def test_shard_configs_are_checked() -> None:
    assert shard_config(None) is None and shard_config({"references_per_shard": None}) is None
    filled = shard_config({"references_per_shard": 64, "workers": 4})
    assert (filled.backend, filled.threads, filled.devices) == ("direct", 1, None)  # defaults
    with pytest.raises(TkoopConfigError, match="unknown tracking backend"):
        ShardConfig(references_per_shard=4, backend="mpi").validate()
    with pytest.raises(TkoopConfigError, match="references_per_shard must be >= 1"):
        ShardConfig(references_per_shard=0).validate()
    with pytest.raises(TkoopConfigError, match="needs method and model, or fixed"):
        ControllerSpec().build(None, 0)
