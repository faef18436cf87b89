"""Koopman training over two CPU processes (torch.distributed, gloo) matches one process
with the same global minibatch: the same loss curve and the same weights."""

from __future__ import annotations

import os
import pathlib

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.models import KoopmanModel, LocalKoopmanModel
from tkoop.objectives import KoopmanKStepLoss
from tkoop.training import TrainConfig, train_world_model

N_STATE, N_ACT, H = 3, 2, 4


def _dataset(path: pathlib.Path) -> TrajectoryDataset:
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    x = torch.randn(16, 30, N_STATE, generator=g).cumsum(1) * 0.1
    u = torch.randn(16, 30, N_ACT, generator=g)
    meta = DatasetMeta(kind="initial", robot="linear", terrain="none",
                       state_layout={"dim": N_STATE}, action_dim=N_ACT)
    td = TensorDict(state=x, action=u, batch_size=[16, 30])
    ds = TrajectoryDataset.create(path, meta, td[0, 0], capacity=16 * 30)
    ds.extend(td)
    return ds


class _Counting(KoopmanKStepLoss):
    seen: list[int] = []  # windows per minibatch, in this process

    def forward(self, td):
        self.seen.append(td.shape[0])
        return super().forward(td)


def _make(local: bool):
    if not local:
        return KoopmanModel(N_STATE, N_ACT, 6, hidden=8, blocks=1)
    model = LocalKoopmanModel(N_STATE, N_ACT, 6, num_clusters=2, hidden=8, blocks=1)
    model.gmm.fit(torch.randn(64, N_STATE, generator=torch.Generator().manual_seed(0)))
    return model  # DKRL: its inherited A and B take no gradient


class _StopAfterFirstEpoch:
    def log_metrics(self, metrics: dict, step: int) -> None:
        raise KeyboardInterrupt("stopped after epoch 1 (its checkpoint is written)")


def _train(path: pathlib.Path, local: bool = False, checkpoint: str | None = None,
           logger=None) -> tuple[list[float], dict, list[int]]:
    ds = TrajectoryDataset.load(path)
    torch.set_num_threads(1)
    cfg = TrainConfig(epochs=3, batch_size=8, seed=0)
    _Counting.seen = []
    result = train_world_model(lambda: _make(local), lambda m: _Counting(m), ds, H, cfg,
                               progress=False, checkpoint=checkpoint, logger=logger)
    return [row["loss"] for row in result.history], result.model.state_dict(), _Counting.seen


def _worker(rank: int, world: int, data: str, init: str, out: str, local: bool,
            checkpoints: tuple[str | None, ...] = (None, None)) -> None:
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        losses, weights, seen = _train(pathlib.Path(data), local, checkpoints[rank])
        torch.save({"losses": losses, "weights": weights, "seen": seen}, f"{out}.{rank}")
    finally:
        dist.destroy_process_group()


@pytest.mark.skipif(not dist.is_available(), reason="torch.distributed is not built in")
@pytest.mark.parametrize("local", [False, True], ids=["koopman", "dkrl"])
def test_two_processes_match_one_with_the_same_global_batch(tmp_path, local) -> None:
    _dataset(tmp_path / "data")
    want_losses, want_weights, seen = _train(tmp_path / "data", local)
    assert set(seen) == {8}
    init = f"file://{tmp_path / 'rendezvous'}"
    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")
    mp.spawn(_worker, args=(2, str(tmp_path / "data"), init, str(tmp_path / "out"), local),
             nprocs=2)
    for rank in range(2):
        got = torch.load(tmp_path / f"out.{rank}", weights_only=True)
        assert set(got["seen"]) == {4} and len(got["seen"]) == len(seen)  # a half each
        assert got["losses"] == pytest.approx(want_losses, rel=1e-5)  # float32 sums
        for name, tensor in want_weights.items():
            torch.testing.assert_close(got["weights"][name], tensor, rtol=1e-4, atol=1e-6)


@pytest.mark.skipif(not dist.is_available(), reason="torch.distributed is not built in")
def test_two_processes_resume_from_rank_0s_checkpoint(tmp_path) -> None:
    """A training stopped after epoch 1 of 3 resumes on two processes from the file rank 0
    reads (rank 1 is given a path that does not exist: it gets rank 0's state, or the two
    would run different epochs and their collectives would not match), and ends like one
    uninterrupted process."""
    _dataset(tmp_path / "data")
    want_losses, want_weights, seen = _train(tmp_path / "data")
    partial = tmp_path / "partial.pt"
    with pytest.raises(KeyboardInterrupt):
        _train(tmp_path / "data", checkpoint=str(partial), logger=_StopAfterFirstEpoch())
    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")
    mp.spawn(_worker, args=(2, str(tmp_path / "data"), f"file://{tmp_path / 'rendezvous'}",
                            str(tmp_path / "out"), False,
                            (str(partial), str(tmp_path / "missing.pt"))), nprocs=2)
    for rank in range(2):
        got = torch.load(tmp_path / f"out.{rank}", weights_only=True)
        assert len(got["seen"]) == 2 * len(seen) // 3  # epochs 2 and 3 only
        assert got["losses"] == pytest.approx(want_losses, rel=1e-5)
        for name, tensor in want_weights.items():
            torch.testing.assert_close(got["weights"][name], tensor, rtol=1e-4, atol=1e-6)
    assert not (tmp_path / "missing.pt").exists()  # only rank 0 writes
