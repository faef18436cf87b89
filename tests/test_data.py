"""Datasets: round trip, refusals, in-place growth, slice replay, collection = env state."""

from __future__ import annotations

import json
import pathlib

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from tkoop import TkoopDataError
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.data.collect import add_reference_noise, collect_walking_trajectories
from tkoop.envs import CommandConfig, LeggedEnv, LeggedEnvConfig

LAYOUT = {"dim": 4, "fields": [["x", 4]]}


def _trajectories(num: int, length: int, first_id: int = 0) -> TensorDict:
    """state = (trajectory number, step, step^2, 1): every row says where it came from."""
    traj = torch.arange(first_id, first_id + num, dtype=torch.float32)[:, None].expand(num, length)
    step = torch.arange(length, dtype=torch.float32).expand(num, length)
    state = torch.stack([traj, step, step.square(), torch.ones_like(step)], -1)
    return TensorDict(state=state, action=torch.randn(num, length, 2),
                      command=torch.randn(num, length, 4), batch_size=[num, length])


def _new(path: pathlib.Path, capacity: int = 1000) -> TrajectoryDataset:
    meta = DatasetMeta(kind="initial", robot="go2", terrain="flat", state_layout=LAYOUT,
                       action_dim=2, seed=3)
    return TrajectoryDataset.create(path, meta, _trajectories(1, 1)[0, 0], capacity=capacity)


def test_round_trip(tmp_path: pathlib.Path) -> None:
    data = _trajectories(6, 20)
    ds = _new(tmp_path / "d")
    ds.extend(data)
    mean, std = ds.update_statistics()
    again = TrajectoryDataset.load(tmp_path / "d", robot="go2", state_layout=LAYOUT)
    assert len(again) == 120 and again.num_trajectories == 6
    assert torch.equal(again.rows["state"], data["state"].reshape(-1, 4))
    assert torch.equal(again.rows["action"], data["action"].reshape(-1, 2))
    assert again.rows["traj_id"].tolist() == [i for i in range(6) for _ in range(20)]
    torch.testing.assert_close(torch.tensor(again.meta.state_mean).float(), mean)
    # by hand: the step column is 0..19 in every trajectory: mean 9.5
    assert again.meta.state_mean[1] == pytest.approx(9.5)
    assert again.meta.state_std[3] == pytest.approx(1e-3)  # constant column: STD_FLOOR


def test_refuses_other_robots_layouts_and_damaged_files(tmp_path: pathlib.Path) -> None:
    ds = _new(tmp_path / "d")
    ds.extend(_trajectories(4, 10))
    with pytest.raises(TkoopDataError, match="robot 'go2', not 'g1'"):
        TrajectoryDataset.load(tmp_path / "d", robot="g1")
    with pytest.raises(TkoopDataError, match="state layout"):
        TrajectoryDataset.load(tmp_path / "d", state_layout={"dim": 35})
    state_file = tmp_path / "d" / "storage" / "state.memmap"
    raw = bytearray(state_file.read_bytes())
    raw[8] ^= 0xFF  # flip bits inside the filled rows
    state_file.write_bytes(bytes(raw))
    with pytest.raises(TkoopDataError, match="do not match their hash"):
        TrajectoryDataset.load(tmp_path / "d")
    state_file.write_bytes(bytes(raw[: len(raw) // 2]))  # truncated
    with pytest.raises(TkoopDataError, match="truncated"):
        TrajectoryDataset.load(tmp_path / "d")
    (tmp_path / "d" / "metadata.json").write_text("{not json")
    with pytest.raises(TkoopDataError, match="corrupt"):
        TrajectoryDataset.load(tmp_path / "d")
    with pytest.raises(TkoopDataError, match="no dataset"):
        TrajectoryDataset.load(tmp_path / "missing")


def test_extend_appends_in_place_without_copying(tmp_path: pathlib.Path) -> None:
    """D(k+1) = D(k) U D_incre: one call; the old rows keep their memory and bytes."""
    ds = _new(tmp_path / "d", capacity=500)
    ds.extend(_trajectories(5, 10))
    old = ds.rows["state"]
    pointer, before = old.data_ptr(), old.clone()
    size = (tmp_path / "d" / "storage" / "state.memmap").stat().st_size
    valid = torch.ones(3, 12, dtype=torch.bool)
    valid[1, 7:] = False  # a trajectory that failed after 7 steps
    ds.extend(_trajectories(3, 12, first_id=5), valid)
    assert len(ds) == 50 + 12 + 7 + 12 and ds.num_trajectories == 8
    assert ds.rows["state"].data_ptr() == pointer  # the same memory map
    assert torch.equal(ds.rows["state"][:50], before)
    assert (tmp_path / "d" / "storage" / "state.memmap").stat().st_size == size
    assert ds.rows["traj_id"][50:].unique().tolist() == [5, 6, 7]
    again = TrajectoryDataset.load(tmp_path / "d")
    assert len(again) == len(ds)
    with pytest.raises(TkoopDataError, match="NaN"):
        bad = _trajectories(1, 5)
        bad["state"][0, 2, 0] = float("nan")
        ds.extend(bad)
    with pytest.raises(TkoopDataError, match="full"):
        ds.extend(_trajectories(50, 10))


def test_slices_never_mix_trajectories(tmp_path: pathlib.Path) -> None:
    ds = _new(tmp_path / "d", capacity=2000)
    ds.extend(_trajectories(20, 30))
    short = torch.ones(4, 30, dtype=torch.bool)
    short[:, 10:] = False  # four trajectories of 10 steps: too short for a slice of 17
    ds.extend(_trajectories(4, 30, first_id=20), short)
    buffer = ds.replay_buffer(slice_len=17, batch_size=64,
                              generator=torch.Generator().manual_seed(0))
    seen = set()
    for _ in range(30):
        batch = buffer.sample()
        assert batch.batch_size == torch.Size([64, 17])
        state = batch["state"]
        assert (state[:, :, 0] == state[:, :1, 0]).all()  # one trajectory per slice
        assert (state[:, 1:, 1] - state[:, :-1, 1] == 1).all()  # consecutive steps
        assert torch.equal(batch["traj_id"].float(), state[:, :, 0])
        seen |= set(state[:, 0, 0].long().tolist())
    assert seen <= set(range(20)) and len(seen) == 20  # all long ones, none of the short


def test_reference_noise_is_bounded_and_seeded() -> None:
    states = torch.randn(50, 100, 35)
    noisy = add_reference_noise(states, 0.05, seed=7)
    diff = noisy - states
    assert diff.abs().max() <= 0.05 + 1e-6
    assert diff.abs().max() > 0.049  # U(-0.05, 0.05) on 175k entries reaches the edges
    assert abs(float(diff.mean())) < 1e-3
    assert torch.equal(noisy, add_reference_noise(states, 0.05, seed=7))
    assert not torch.equal(noisy, add_reference_noise(states, 0.05, seed=8))


class _Gait(torch.nn.Module):
    """A fixed open-loop trot-like policy: u = q0 + 0.15 sin(observation-free phase)."""

    def __init__(self, q0: torch.Tensor) -> None:
        super().__init__()
        self.q0 = q0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        phase = observation[:, 12:24].sum(-1, keepdim=True)  # joint positions drive it
        return self.q0 + 0.15 * torch.sin(3.0 * phase)


def test_collected_states_are_the_envs_states() -> None:
    cfg = LeggedEnvConfig(max_episode_steps=100,
                          commands=CommandConfig(resample_interval_s=None))
    env = LeggedEnv("go2", num_envs=6, seed=4, config=cfg)
    policy = TensorDictModule(_Gait(torch.as_tensor(env.spec.default_pose)),
                              in_keys=["observation"], out_keys=["action"])
    run = collect_walking_trajectories(env, policy, 4, 30, exploration="deterministic",
                                       progress=False)
    assert run.batch_size == torch.Size([4, 31])
    # replay row 0's physics state with the recorded actions: the same states, bit for bit
    replay = LeggedEnv("go2", num_envs=4, seed=0, config=cfg)
    td = replay.reset(TensorDict(mj_state=run[:, 0]["mj_state"], command=run[:, 0]["command"],
                                 batch_size=[4]), set_state=True)
    assert torch.equal(td["state"], run[:, 0]["state"])
    for t in range(30):
        td = replay.step(td.set("action", run[:, t]["action"]))["next"]
        assert torch.equal(td["state"], run[:, t + 1]["state"])
    held = run["command"][..., [0, 1, 3]]  # (v_x, v_y, heading); w_z follows the heading
    assert (held == held[:, :1]).all()
    env.close()
    replay.close()


def test_collection_needs_held_commands() -> None:
    env = LeggedEnv("go2", num_envs=2)
    with pytest.raises(TkoopDataError, match="resample_interval_s=None"):
        collect_walking_trajectories(env, None, 2, 10)
    env.close()


def test_metadata_is_plain_json(tmp_path: pathlib.Path) -> None:
    ds = _new(tmp_path / "d")
    ds.extend(_trajectories(2, 5))
    meta = json.loads((tmp_path / "d" / "metadata.json").read_text())
    assert meta["num_steps"] == 10 and meta["robot"] == "go2" and meta["seed"] == 3
    assert meta["chunks"][0]["stop"] == 10


def test_window_replay_weighs_every_window_equally() -> None:
    """Ten trajectories of 101 rows and one of 201, windows of 17: uniform over windows the
    long one holds 185 / (10 * 85 + 185) = 17.9 % of the draws; TorchRL's SliceSampler
    (uniform over trajectories, ``weighting="trajectory"``) gives it 1 / 11 = 9.1 %."""
    from tkoop.data import slice_replay_buffer

    ids = torch.cat([torch.arange(10).repeat_interleave(101), torch.full((201,), 10)])
    step = torch.cat([torch.arange(101).repeat(10), torch.arange(201)])
    rows = TensorDict(state=step.float()[:, None], action=torch.zeros(len(ids), 1),
                      traj_id=ids, batch_size=[len(ids)])
    share = {}
    for weighting in ("window", "trajectory"):
        buffer = slice_replay_buffer(rows, 17, 4000, torch.Generator().manual_seed(0),
                                     weighting=weighting)
        batch = buffer.sample()
        assert batch.batch_size == (4000, 17)
        assert bool((batch["traj_id"] == batch["traj_id"][:, :1]).all())  # one trajectory
        assert bool((batch["state"].diff(dim=1) == 1).all())  # consecutive steps
        share[weighting] = float((batch["traj_id"][:, 0] == 10).float().mean())
    # binomial standard error at n = 4000 is about 0.006
    assert share["window"] == pytest.approx(185 / 1035, abs=0.02)
    assert share["trajectory"] == pytest.approx(1 / 11, abs=0.02)
