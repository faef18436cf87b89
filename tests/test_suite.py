"""tkoop.suite.load_suite: the splits of D(0) and R, and Algorithm 1's stopping rule."""

from __future__ import annotations

import pathlib

import torch
from tensordict import TensorDict

from tkoop.algorithms import track_converge_selection, track_converge_stop
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.robots import get_robot_spec
from tkoop.suite import load_suite

SPEC = get_robot_spec("go2")
LAYOUT = {"num_joints": 12, "with_orientation": True, "fields": [
    ["joint_pos", 12], ["joint_vel", 12], ["base_height", 1], ["base_lin_vel", 3],
    ["base_quat", 4], ["base_ang_vel", 3]], "dim": 35}


def _dataset(path: pathlib.Path, kind: str, num: int, length: int) -> TrajectoryDataset:
    """Trajectory i has state[..., 0] = i and state[..., 1] = its step: ids can be read back."""
    g = torch.Generator().manual_seed(len(kind))
    state = torch.randn(num, length, 35, generator=g)
    state[..., 0] = torch.arange(num, dtype=torch.float32)[:, None]
    state[..., 1] = torch.arange(length, dtype=torch.float32)[None]
    rows = TensorDict(state=state, action=torch.randn(num, length, 12, generator=g),
                      command=torch.zeros(num, length, 4), mj_state=torch.zeros(num, length, 38),
                      batch_size=[num, length])
    if kind == "references":
        rows.set("state_noisy", state + 0.01)
    meta = DatasetMeta(kind=kind, robot="go2", terrain="flat", state_layout=LAYOUT,
                       action_dim=12)
    dataset = TrajectoryDataset.create(path, meta, rows[0, 0], capacity=num * length)
    dataset.extend(rows)
    return dataset


def test_splits_are_disjoint_and_windows_are_the_offsets(tmp_path: pathlib.Path) -> None:
    _dataset(tmp_path / "initial", "initial", 20, 10)
    _dataset(tmp_path / "references", "references", 12, 30)
    suite = load_suite(str(tmp_path / "initial"), str(tmp_path / "references"), held_out=0.25,
                       eval_references=4, increment_offsets=(0, 5), seed=3)
    eval_ids = suite.eval_refs["state"][:, 0, 0].long()
    windows = suite.increment_refs["state"]
    inc_ids = windows[:, 0, 0].long()
    assert len(eval_ids) == 4 and len(set(eval_ids.tolist())) == 4
    assert not set(eval_ids.tolist()) & set(inc_ids.tolist())  # never tracked for data
    assert sorted(set(inc_ids.tolist())) == sorted(set(range(12)) - set(eval_ids.tolist()))
    # each of the 8 increment references gives one window per offset, all of length 30 - 5
    assert windows.shape[:2] == (16, 25)
    assert windows[:8, 0, 1].tolist() == [0.0] * 8 and windows[8:, 0, 1].tolist() == [5.0] * 8
    assert inc_ids[:8].tolist() == inc_ids[8:].tolist()
    # D(0): 5 held-out trajectories (25 %), the rest trained on, disjoint
    held = {int(t["state"][0, 0]) for t in suite.held_out}
    assert len(held) == 5 and not held & set(suite.train_ids.tolist())
    assert suite.eps_fail == SPEC.failure_threshold("flat") == 0.16  # Table 4 fallback
    given = load_suite(str(tmp_path / "initial"), str(tmp_path / "references"),
                       eval_references=4, eps_fail=0.2)
    assert given.eps_fail == 0.2


def test_track_converge_stops_at_the_first_non_improvement() -> None:
    assert track_converge_stop([100.0, 120.0, 119.0]) == 2
    assert track_converge_stop([100.0, 100.0]) == 1  # a tie is no improvement
    assert track_converge_stop([100.0, 120.0, 140.0]) is None
    # min_improvement: a gain of 3 steps is not enough when 5 are required
    assert track_converge_stop([100.0, 103.0], min_improvement=5.0) == 1
    assert track_converge_stop([100.0, 106.0], min_improvement=5.0) is None
    # patience 2: one dip is forgiven if the next iteration beats the best before it
    assert track_converge_stop([100.0, 90.0, 101.0], patience=2) is None
    assert track_converge_stop([100.0, 90.0, 99.0], patience=2) == 2


def test_track_converge_selection_returns_the_best_seen_earliest_on_ties() -> None:
    assert track_converge_selection([100.0, 120.0, 119.0]) == 1
    assert track_converge_selection([100.0, 90.0, 200.0]) == 0  # T(2) is never reached
    assert track_converge_selection([100.0, 90.0, 200.0], patience=2) == 2
    assert track_converge_selection([100.0, 100.0]) == 0  # tie: the earlier model
    assert track_converge_selection([120.0, 100.0, 120.0], patience=2) == 0
