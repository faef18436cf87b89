"""Algorithm 1's loop on a small linear system: growth of n and D, the ablation switches,
TrackConverge, and exact resumption after an interrupted iteration."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from tkoop import TkoopConfigError, TkoopDataError
from tkoop.algorithms import IncrementalConfig, IncrementalLearner, IterationRecord
from tkoop.data import DatasetMeta, TrajectoryDataset, TrajectoryUnion

A_TRUE = torch.tensor([[0.9, 0.2], [-0.1, 0.8]])
B_TRUE = torch.tensor([[0.0], [0.5]])
LAYOUT = {"num_joints": 1, "with_orientation": False, "fields": [["joint_pos", 2]], "dim": 2}


def _rollout(x0: torch.Tensor, gain: float, steps: int, seed: int) -> TensorDict:
    """x+ = A x + B u with u = -gain x_1 + noise: [N, steps + 1] rows of state and action."""
    g = torch.Generator().manual_seed(seed)
    xs, us = [x0], []
    for _ in range(steps + 1):
        u = -gain * xs[-1][:, 1:] + 0.1 * torch.randn(x0.shape[0], 1, generator=g)
        us.append(u)
        xs.append(xs[-1] @ A_TRUE.T + u @ B_TRUE.T
                  + 0.01 * torch.randn(x0.shape[0], 2, generator=g))  # process noise
    return TensorDict(state=torch.stack(xs[:-1], 1), action=torch.stack(us, 1),
                      batch_size=[x0.shape[0], steps + 1])


def _dataset(path: pathlib.Path, trajectories: TensorDict) -> TrajectoryDataset:
    meta = DatasetMeta(kind="initial", robot="linear", terrain="flat", state_layout=LAYOUT,
                       action_dim=1)
    dataset = TrajectoryDataset.create(path, meta, trajectories[0, 0], capacity=10_000)
    dataset.extend(trajectories)
    return dataset


class LeastSquaresModel(nn.Module):
    """x+ = [A B] [x; u] fitted by least squares; ``latent_dim`` only recorded."""

    def __init__(self, weight: torch.Tensor, latent_dim: int) -> None:
        super().__init__()
        self.register_buffer("weight", weight)
        self.latent_dim = latent_dim


class Callables:
    """train / track / evaluate for the linear system, counting calls, optionally failing."""

    def __init__(self, t_sur: list[float], fail_on: str | None = None) -> None:
        self.t_sur, self.fail_on, self.calls = t_sur, fail_on, {"train": 0, "track": 0}
        self.checkpoints: list[pathlib.Path] = []

    def train(self, n: int, data: TrajectoryUnion, ids: torch.Tensor, iteration: int = 0,
              checkpoint=None):
        self.calls["train"] += 1
        self.checkpoints.append(checkpoint)
        checkpoint.parent.mkdir(parents=True, exist_ok=True)  # as train_world_model writes
        checkpoint.write_bytes(b"partial state")  # its state after each epoch
        rows = data.rows[torch.isin(data.rows.get("traj_id"), ids)]
        same = rows.get("traj_id")[1:] == rows.get("traj_id")[:-1]
        xu = torch.cat([rows.get("state"), rows.get("action")], -1)[:-1][same].double()
        target = rows.get("state")[1:][same].double()
        weight = torch.linalg.lstsq(xu, target).solution.T
        if self.fail_on == f"train{self.calls['train']}":
            raise RuntimeError("interrupted during training")
        return LeastSquaresModel(weight, n), {"final_loss": float((xu @ weight.T - target)
                                                                  .pow(2).mean()),
                                              "rows": int(xu.shape[0])}

    def track(self, model: LeastSquaresModel) -> SimpleNamespace:
        """What the learner reads of a :class:`tkoop.tracking.TrackingResult`."""
        self.calls["track"] += 1
        index = self.calls["track"] - 1
        data = _rollout(torch.ones(3, 2) * 0.5, gain=1.0, steps=8, seed=100 + index)
        valid = torch.ones(3, 9, dtype=torch.bool)
        valid[0, 5:] = False  # a "failed" robot: its rows after the failure are dropped
        if self.fail_on == f"track{self.calls['track']}":
            raise RuntimeError("interrupted during tracking")
        return SimpleNamespace(metrics={"T_sur": self.t_sur[min(index, len(self.t_sur) - 1)]},
                               data=data, valid=valid)

    def evaluate(self, model: LeastSquaresModel) -> dict:
        return {"E_pre": {"1": float(model.weight.abs().sum())}, "eval_T_sur": 0.0}


def _flat(record: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in record.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}/"))
        elif key not in ("seconds", "model_sha256"):  # the file's bytes follow LAPACK's
            out[prefix + key] = value                   # last bits (checked on their own)
    return out


def _learner(run_dir, initial, cfg, calls) -> IncrementalLearner:
    ids = torch.arange(initial.num_trajectories)
    return IncrementalLearner(
        run_dir, initial, ids, cfg, train=calls.train, track=calls.track,
        evaluate=calls.evaluate,
        save_model=lambda m, s: {"weight": m.weight, "latent_dim": m.latent_dim},
        load_model=lambda p: LeastSquaresModel(p["weight"], p["latent_dim"]))


@pytest.fixture()
def initial(tmp_path) -> TrajectoryDataset:
    return _dataset(tmp_path / "d0", _rollout(torch.randn(6, 2, generator=torch.Generator()
                                                          .manual_seed(0)), 0.5, 10, 0))


def test_algorithm_grows_n_and_d_and_stops_on_track_converge(tmp_path, initial) -> None:
    calls = Callables(t_sur=[10.0, 20.0, 15.0, 30.0])
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=5)
    records = _learner(tmp_path / "run", initial, cfg, calls).run(progress=False)
    # T(2) did not improve on T(1): stop there (TrackConverge), T(1) is returned
    assert [r.latent_dim for r in records] == [4, 7, 10]
    increment_rows = 5 + 9 + 9  # the failed robot keeps 5 of its 9 rows
    steps = [r.dataset_steps for r in records]
    assert steps == [len(initial), len(initial) + increment_rows,
                     len(initial) + 2 * increment_rows]
    assert [r.train["rows"] for r in records] == [s - n for s, n in zip(
        steps, [6, 9, 12])]  # one transition fewer than rows per trajectory
    learner = _learner(tmp_path / "run", initial, cfg, Callables([0.0]))
    assert learner.converged and learner.best.iteration == 1
    # each training was offered its own partial-state file, deleted once T(j).pt was saved
    models = tmp_path / "run" / "models"
    assert calls.checkpoints == [models / f"T{j}.partial.pt" for j in range(3)]
    assert sorted(p.name for p in models.iterdir()) == ["T0.pt", "T1.pt", "T2.pt"]
    assert TrajectoryDataset.load(tmp_path / "run" / "increments").num_trajectories == 6


@pytest.mark.parametrize("data_increment, dimension_increment", [(False, True), (True, False)])
def test_ablation_switches(tmp_path, initial, data_increment, dimension_increment) -> None:
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=2,
                            data_increment=data_increment,
                            dimension_increment=dimension_increment)
    records = _learner(tmp_path / "run", initial, cfg, Callables([1.0, 2.0, 3.0])).run(
        progress=False)
    dims = [r.latent_dim for r in records]
    steps = [r.dataset_steps for r in records]
    assert dims == ([4, 7, 10] if dimension_increment else [4, 4, 4])
    assert (steps[0] == steps[-1]) == (not data_increment)


def _assert_same_run(tmp_path, resumed: list, reference: list) -> None:
    """Run b's records equal run a's (up to LAPACK's last-bit differences between calls)
    and its D_incre rows equal a's."""
    assert len(resumed) == len(reference)
    for got, want in zip(resumed, reference):
        assert _flat(got.to_json()) == pytest.approx(_flat(want.to_json()), rel=1e-9)
    a = TrajectoryDataset.load(tmp_path / "a" / "increments")
    b = TrajectoryDataset.load(tmp_path / "b" / "increments")
    assert len(a) == len(b) and torch.equal(a.rows.get("state"), b.rows.get("state"))


@pytest.mark.parametrize("fail_on", ["train2", "track2", "train3"])
def test_interrupted_run_resumes_to_the_same_result(tmp_path, initial, fail_on) -> None:
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=3)
    reference = _learner(tmp_path / "a", initial, cfg, Callables([1.0, 2.0, 3.0, 4.0])).run(
        progress=False)
    broken = Callables([1.0, 2.0, 3.0, 4.0], fail_on=fail_on)
    with pytest.raises(RuntimeError, match="interrupted"):
        _learner(tmp_path / "b", initial, cfg, broken).run(progress=False)
    # the restarted run must not re-track what was saved, nor append D_incre twice
    resumed_calls = Callables([1.0, 2.0, 3.0, 4.0])
    resumed_calls.calls["track"] = broken.calls["track"] - (1 if fail_on.startswith("track")
                                                            else 0)
    resumed = _learner(tmp_path / "b", initial, cfg, resumed_calls).run(progress=False)
    _assert_same_run(tmp_path, resumed, reference)


_KILLED_RUN = """
import pathlib, sys
from test_incremental import Callables, IncrementalConfig, _learner
from tkoop.data import TrajectoryDataset
root = pathlib.Path(sys.argv[1])
cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=3)
_learner(root / "b", TrajectoryDataset.load(root / "d0"), cfg,
         Callables([1.0, 2.0, 3.0, 4.0])).run(progress=False)
"""


@pytest.mark.parametrize("kill_at", ["train:1", "track:1", "extend:2"])
def test_a_sigkilled_run_resumes_to_the_same_records_and_data(tmp_path, initial,
                                                              kill_at) -> None:
    """SIGKILLed right after T(1)'s training, after T(1)'s tracking and after appending
    D_incre(2), each before its result was saved (``TKOOP_KILL_AT``): the resumed run
    redoes only the unsaved step and ends with the uninterrupted run's records and data."""
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=3)
    reference = _learner(tmp_path / "a", initial, cfg, Callables([1.0, 2.0, 3.0, 4.0])).run(
        progress=False)
    tests = str(pathlib.Path(__file__).parent)
    env = {**os.environ, "TKOOP_KILL_AT": kill_at,
           "PYTHONPATH": os.pathsep.join([tests, os.environ.get("PYTHONPATH", "")])}
    killed = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(tmp_path)], env=env,
                            capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    saved = sorted(p.name for p in (tmp_path / "b" / "tracking").glob("T*.pt"))
    assert saved == {"train:1": ["T0.pt"], "track:1": ["T0.pt"],
                     "extend:2": ["T0.pt", "T1.pt"]}[kill_at]
    resumed_calls = Callables([1.0, 2.0, 3.0, 4.0])
    resumed_calls.calls["track"] = len(saved)  # the trackings the killed run saved
    resumed = _learner(tmp_path / "b", initial, cfg, resumed_calls).run(progress=False)
    assert resumed_calls.calls["train"] == {"train:1": 3, "track:1": 2, "extend:2": 2}[kill_at]
    _assert_same_run(tmp_path, resumed, reference)


def test_patience_lets_the_loop_pass_a_dip(tmp_path, initial) -> None:
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=5, patience=2)
    records = _learner(tmp_path / "run", initial, cfg,
                       Callables([10.0, 5.0, 20.0, 15.0, 12.0, 30.0])).run(progress=False)
    # 5 < 10 is one dip (patience 2 goes on), 20 improves, 15 and 12 do not: stop after T(4)
    assert len(records) == 5
    learner = _learner(tmp_path / "run", initial, cfg, Callables([0.0]))
    assert learner.converged and learner.best.iteration == 2


def test_bootstrap_shares_iterations(tmp_path, initial) -> None:
    first = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=3)
    source = _learner(tmp_path / "a", initial, first, Callables([10.0, 20.0, 15.0]))
    source.run(progress=False)
    assert len(source.records) == 3
    longer = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=3, patience=4)
    calls = Callables([10.0, 20.0, 15.0, 25.0])
    calls.calls["track"] = 3  # the three trackings already done by the source run
    target = _learner(tmp_path / "b", initial, longer, calls)
    target.bootstrap(source, iterations=3)
    records = target.run(progress=False)
    assert [r.latent_dim for r in records] == [4, 7, 10, 13]
    assert calls.calls["train"] == 1  # only T(3) was trained
    assert records[3].dataset_steps == records[2].dataset_steps + 23


def test_models_are_checked_against_the_sha256_their_records_hold(tmp_path, initial) -> None:
    """Each record holds its model file's SHA-256 (hashlib over the bytes); a chain that
    shares another's T(0) holds the same hash for a byte-equal copy; a model file replaced
    by another run's (here T(1)'s bytes in T(0)'s place) is refused on load, by name."""
    import hashlib

    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=1)
    source = _learner(tmp_path / "a", initial, cfg, Callables([10.0, 20.0]))
    records = source.run(progress=False)
    for r in records:
        path = tmp_path / "a" / "models" / f"T{r.iteration}.pt"
        assert r.model_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    saved = json.loads((tmp_path / "a" / "state.json").read_text())["records"]
    assert [r["model_sha256"] for r in saved] == [r.model_sha256 for r in records]
    assert records[0].model_sha256 != records[1].model_sha256
    ablation = _learner(tmp_path / "b", initial, IncrementalConfig(
        latent_dim=4, latent_increment=3, max_iterations=1, dimension_increment=False),
        Callables([10.0]))
    ablation.bootstrap(source, iterations=1)
    assert ablation.records[0].model_sha256 == records[0].model_sha256
    assert torch.equal(ablation.model(0).weight, source.model(0).weight)
    (tmp_path / "b" / "models" / "T0.pt").write_bytes(
        (tmp_path / "a" / "models" / "T1.pt").read_bytes())
    with pytest.raises(TkoopDataError, match=r"T0\.pt is corrupt or was changed: its SHA-256 "
                                             r".* not the .* state\.json recorded .*Carry a "
                                             r"run folder whole"):
        ablation.model(0)


def test_a_run_stopped_after_t0_continues_to_the_same_chain(tmp_path, initial) -> None:
    """``run(iterations=1)`` trains and tracks T(0) only; a later ``run()`` of the same
    directory goes on from there and ends where an uninterrupted run ends."""
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=2)
    whole = _learner(tmp_path / "a", initial, cfg, Callables([1.0, 2.0, 3.0])).run(
        progress=False)
    calls = Callables([1.0, 2.0, 3.0])
    first = _learner(tmp_path / "b", initial, cfg, calls).run(progress=False, iterations=1)
    assert len(first) == 1 and calls.calls == {"train": 1, "track": 1}
    later = Callables([1.0, 2.0, 3.0])
    later.calls["track"] = 1  # T(0)'s tracking is saved: the next one is T(1)'s
    rest = _learner(tmp_path / "b", initial, cfg, later).run(progress=False)
    assert later.calls == {"train": 2, "track": 3}  # T(1) and T(2), not T(0) again
    assert [r.latent_dim for r in rest] == [4, 7, 10]
    for got, want in zip(rest, whole):
        assert _flat(got.to_json()) == pytest.approx(_flat(want.to_json()), rel=1e-9)


def test_a_changed_config_is_refused(tmp_path, initial) -> None:
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=1)
    _learner(tmp_path / "run", initial, cfg, Callables([1.0, 2.0])).run(progress=False)
    with pytest.raises(TkoopConfigError, match="another configuration"):
        _learner(tmp_path / "run", initial, IncrementalConfig(latent_dim=5), Callables([1.0]))


def test_truncate_and_union(tmp_path, initial) -> None:
    first = len(initial)
    initial.extend(_rollout(torch.zeros(2, 2), 1.0, 4, 1))
    initial.truncate(first)
    assert len(initial) == first and initial.num_trajectories == 6
    with pytest.raises(TkoopDataError, match="chunk boundary"):
        initial.truncate(first - 3)
    other = _dataset(tmp_path / "other", _rollout(torch.ones(2, 2), 1.0, 4, 2))
    union = TrajectoryUnion([(initial, len(initial)), (other, len(other))])
    ids = union.rows.get("traj_id")
    assert len(union) == first + 10 and torch.unique(ids).tolist() == list(range(8))
    torch.testing.assert_close(union.rows.get("state")[first:], other.rows.get("state"))
    sample = union.replay_buffer(3, 4).sample()
    assert sample.batch_size == torch.Size([4, 3])
    assert bool((sample.get("traj_id") == sample.get("traj_id")[:, :1]).all())


def test_iteration_records_read_back_from_both_state_json_layouts() -> None:
    record = IterationRecord(iteration=1, latent_dim=7, dataset_steps=90, increment_steps=23,
                             train={"epochs": 3}, evaluation={"E_pre": {"1": 0.5}},
                             increment_T_sur=12.5, increment_tracking={"T_sur": 12.5})
    assert IterationRecord.from_json(json.loads(json.dumps(record.to_json()))) == record
    # the flat layout of runs started before IterationRecord: evaluation keys at top level
    flat = {k: v for k, v in record.to_json().items() if k != "evaluation"}
    assert IterationRecord.from_json({**flat, "E_pre": {"1": 0.5}}) == record
    baseline = IterationRecord.from_json({"iteration": 0, "latent_dim": 4, "dataset_steps": 5,
                                          "increment_steps": 0, "train": {}, "seconds": 1.0})
    assert baseline.increment_T_sur is None and baseline.evaluation == {}


def test_the_last_iteration_can_go_untracked(tmp_path, initial) -> None:
    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=2, patience=3)
    calls = Callables([1.0, 2.0, 3.0])
    learner = _learner(tmp_path / "run", initial, cfg, calls)
    learner.track_last = False
    records = learner.run(progress=False)
    assert calls.calls["track"] == 2  # T(0) and T(1) feed D_incre; T(2)'s would feed nothing
    assert [r.increment_T_sur for r in records] == [1.0, 2.0, None]
    assert learner.best.iteration == 1 and learner.converged


@pytest.mark.parametrize("tracking_gone", [False, True])
def test_a_chain_carried_without_its_increments_rebuilds_them_and_ends_alike(
        tmp_path, initial, tracking_gone) -> None:
    """A chain moved to another machine without ``increments/`` (D_incre, hundreds of MB)
    and its ``tracking/``: the resumed chain rebuilds D_incre(1..j) from the saved
    tracking, or tracks T(j-1) again where that is gone too, and ends as an uninterrupted
    run does."""
    import shutil

    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=2)
    whole = _learner(tmp_path / "a", initial, cfg, Callables([1.0, 2.0, 3.0])).run(
        progress=False)
    _learner(tmp_path / "b", initial, cfg, Callables([1.0, 2.0, 3.0])).run(
        progress=False, iterations=2)
    shutil.rmtree(tmp_path / "b" / "increments")
    if tracking_gone:
        shutil.rmtree(tmp_path / "b" / "tracking")
    later = Callables([1.0, 2.0, 3.0])
    # the counter seeds Callables' tracking data: with tracking/ gone, T(0) and T(1) are
    # tracked again (calls 1, 2, the same data as the first time); then T(2) (call 3)
    later.calls["track"] = 0 if tracking_gone else 2
    rest = _learner(tmp_path / "b", initial, cfg, later).run(progress=False)
    assert later.calls == {"train": 1, "track": 3}  # T(2) alone trained
    for got, want in zip(rest, whole):
        assert _flat(got.to_json()) == pytest.approx(_flat(want.to_json()), rel=1e-9)
    a = TrajectoryDataset.load(tmp_path / "a" / "increments")
    b = TrajectoryDataset.load(tmp_path / "b" / "increments")
    assert len(a) == len(b) == whole[-1].increment_steps
    assert torch.equal(a.rows.get("state"), b.rows.get("state"))


def test_rebuilt_increments_that_disagree_with_the_records_are_refused(tmp_path,
                                                                       initial) -> None:
    import shutil

    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=2)
    _learner(tmp_path / "b", initial, cfg, Callables([1.0, 2.0, 3.0])).run(
        progress=False, iterations=2)
    shutil.rmtree(tmp_path / "b" / "increments")
    state = json.loads((tmp_path / "b" / "state.json").read_text())
    state["records"][1]["increment_steps"] += 1  # written with other tracking data
    (tmp_path / "b" / "state.json").write_text(json.dumps(state))
    with pytest.raises(TkoopDataError, match="rebuilding increments/ gave 23 rows for T\\(1\\)"):
        _learner(tmp_path / "b", initial, cfg, Callables([1.0, 2.0, 3.0])).run(progress=False)


def test_a_model_file_named_by_path_is_checked_against_its_chain(tmp_path, initial) -> None:
    """ChainStore.load_model_file (a diagnosis row's ``model: incremental/models/T1.pt``)
    reads the chain's record of T(j) and refuses a file that is not the one recorded; a
    file outside a chain is read as it is."""
    from tkoop.storage import ChainStore

    cfg = IncrementalConfig(latent_dim=4, latent_increment=3, max_iterations=1)
    _learner(tmp_path / "a", initial, cfg, Callables([10.0, 20.0])).run(progress=False)
    models = tmp_path / "a" / "models"
    payload = ChainStore.load_model_file(models / "T1.pt")
    assert payload["latent_dim"] == 7
    loose = tmp_path / "T1.pt"
    loose.write_bytes((models / "T0.pt").read_bytes())
    assert ChainStore.load_model_file(loose)["latent_dim"] == 4
    (models / "T1.pt").write_bytes(loose.read_bytes())
    with pytest.raises(TkoopDataError, match=r"T1\.pt is corrupt or was changed"):
        ChainStore.load_model_file(models / "T1.pt")
