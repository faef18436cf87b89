"""Sharded collection: the same trajectories from one process, two processes and Ray."""

from __future__ import annotations

import importlib.util
import pathlib

import pytest
import torch
from omegaconf import OmegaConf
from recipe_modules import recipe_module

from tkoop import TkoopConfigError
from tkoop.data import TrajectoryDataset
from tkoop.data.parallel import collect_sharded
from tkoop.rl.ppo import load_walking_policy

ROOT = pathlib.Path(__file__).resolve().parents[1]
POLICY = ROOT / "checkpoints" / "ppo" / "flat-go2" / "policy.pt"
KEYS = ("state", "action", "command", "mj_state")
# 10 trajectories from shards of 4 robots: with 2 workers the second wave runs shards 2 and
# 3, and shard 3 (which one process never runs) must be dropped.
COUNT, LENGTH, ROBOTS = 10, 12, 4


@pytest.fixture(scope="module")
def walking() -> tuple[torch.nn.Module, dict]:
    actor, blob = load_walking_policy(str(POLICY))
    return actor, dict(blob["config"]["env"])


def _collect(walking, **kwargs):
    actor, env_cfg = walking
    options = {"seed": 5, "robots_per_shard": ROBOTS, "progress": False}
    options.update(kwargs)
    return collect_sharded(env_cfg, actor, COUNT, LENGTH, **options)


def _assert_same(a, b) -> None:
    for key in KEYS:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


@pytest.fixture(scope="module")
def one_process(walking):
    return _collect(walking, workers=1, backend="direct")


def test_a_shard_depends_on_its_seed_alone(walking, one_process) -> None:
    assert one_process.batch_size == torch.Size([COUNT, LENGTH + 1])
    torch.manual_seed(123)  # the caller's RNG state must not leak into the exploration noise
    _assert_same(_collect(walking, workers=1, backend="direct"), one_process)
    # the noise is real: exploring and acting on the mean differ, and shards differ
    deterministic = _collect(walking, workers=1, backend="direct", exploration="deterministic")
    assert (deterministic["action"] - one_process["action"]).abs().max() > 1e-3
    first, second = one_process["command"][0, 0], one_process["command"][ROBOTS, 0]
    assert not torch.equal(first, second)
    # the rows are x_0..x_L of one robot: its v_x, v_y command holds the whole trajectory
    # (the yaw rate follows the heading command)
    velocity = one_process["command"][..., :2]
    assert torch.equal(velocity[:, :1].expand_as(velocity), velocity)


def test_two_processes_collect_the_same_trajectories(walking, one_process) -> None:
    _assert_same(_collect(walking, workers=2, backend="process"), one_process)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_a_local_ray_cluster_collects_the_same_trajectories(walking, one_process) -> None:
    ray_config = {"num_cpus": 2, "include_dashboard": False, "log_to_driver": False}
    _assert_same(_collect(walking, workers=2, backend="ray", ray_init_config=ray_config),
                 one_process)


def test_bad_options_are_refused(walking, monkeypatch) -> None:
    with pytest.raises(TkoopConfigError, match="unknown collection backend"):
        _collect(walking, backend="threads")
    with pytest.raises(TkoopConfigError, match="workers"):
        _collect(walking, workers=0)
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(TkoopConfigError, match=r"pip install -e '\.\[distributed\]'"):
        _collect(walking, workers=2, backend="ray")


def test_the_datasets_recipe_builds_from_shards(walking, one_process,
                                                tmp_path: pathlib.Path) -> None:
    build = recipe_module("datasets/build.py").build
    actor, env_cfg = walking
    cfg = OmegaConf.create({
        "seed": 5, "scale": "tiny", "policy": str(POLICY),
        "collection": {"backend": "direct", "workers": 1, "ray_init_config": {}},
        "initial": {"num_trajectories": COUNT, "length": LENGTH, "num_envs": ROBOTS,
                    "exploration": "random"}})
    dataset = build(cfg, "initial", actor, {"env": env_cfg}, "sha", tmp_path)
    assert isinstance(dataset, TrajectoryDataset)
    assert dataset.meta.extra["collection"]["backend"] == "direct"
    rows = dataset.trajectories(torch.arange(COUNT))
    torch.testing.assert_close(torch.stack([r["state"] for r in rows]), one_process["state"],
                               rtol=0, atol=0)
