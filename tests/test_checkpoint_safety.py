"""Checkpoints are plain data read by torch's weights-only unpickler: a ``.pt`` file whose
pickle would run code is refused with nothing run, every payload the project writes reads
back, and every committed checkpoint reads under ``weights_only=True``."""

from __future__ import annotations

import pathlib
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tkoop import TkoopDataError
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.methods import (
    METHODS,
    MethodConfig,
    build_loss,
    build_model,
    dataset_statistics,
    load_model,
    model_payload,
)
from tkoop.rl import load_checkpoint, save_checkpoint, tensordict_from_plain, tensordict_to_plain
from tkoop.rl.checkpoint import plain_violation
from tkoop.rl.ppo import load_walking_policy
from tkoop.storage import ChainStore
from tkoop.training import TrainConfig, train_world_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENVELOPE = "tkoop-checkpoint-v1"
N_STATE, N_ACT, H = 4, 2, 3


class _CreatesAFile:
    """Unpickled, it calls ``open(marker, "w")``: what a hostile checkpoint would do."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return open, (str(self.marker), "w")


def _hostile_checkpoint(path: pathlib.Path, marker: pathlib.Path) -> pathlib.Path:
    """The project's envelope, written by plain ``torch.save``, with the object inside a
    walking policy's payload."""
    torch.save({"format": ENVELOPE, "payload": {
        "actor": {"weight": torch.zeros(2)}, "obs_dim": 2, "default_pose": (0.0,),
        "config": {"policy": _CreatesAFile(marker)}}}, path)
    return path


def test_a_checkpoint_whose_pickle_runs_code_is_refused_with_nothing_run(tmp_path) -> None:
    marker = tmp_path / "created-by-the-pickle"
    path = _hostile_checkpoint(tmp_path / "policy.pt", marker)
    with pytest.raises(TkoopDataError) as refused:
        load_checkpoint(path)
    message = str(refused.value)
    assert str(path) in message and "io.open object" in message and "refused" in message
    assert "save_checkpoint" in message and "never load a file from elsewhere" in message
    assert not marker.exists()
    # the file is no dud: the unrestricted unpickler does run it (the file is this test's)
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_the_policy_evaluation_refuses_it_too_leaving_no_file(tmp_path, monkeypatch) -> None:
    """``recipes/ppo/evaluate.py --checkpoint`` and the library reader it goes through."""
    marker = tmp_path / "created-by-the-pickle"
    path = _hostile_checkpoint(tmp_path / "policy.pt", marker)
    with pytest.raises(TkoopDataError, match="refused"):
        load_walking_policy(str(path))
    monkeypatch.syspath_prepend(str(ROOT / "recipes" / "ppo"))
    from evaluate import main as evaluate

    with pytest.raises(TkoopDataError, match=str(path)):
        evaluate(["--checkpoint", str(path), "--num-envs", "1", "--steps", "1"])
    assert not marker.exists()
    sys.modules.pop("evaluate", None)


@dataclass
class _Settings:
    steps: int = 3


@pytest.mark.parametrize(("value", "named"), [
    (np.zeros(3), "numpy.ndarray"), (np.float64(1.5), "numpy.float64"),
    (_Settings(), "_Settings"), (TensorDict(a=torch.zeros(2), batch_size=[2]), "TensorDict"),
    ({1.5: "ok", ("a", 1): "ok", pathlib.Path("x"): "key"}, "Path")])
def test_a_payload_that_could_not_be_read_back_is_refused_before_writing(
        tmp_path, value, named) -> None:
    path = tmp_path / "out.pt"
    with pytest.raises(TkoopDataError, match=named):
        save_checkpoint(path, {"history": [{"x": value}]})
    assert not path.exists() and not list(tmp_path.iterdir())


def test_plain_values_and_state_dicts_pass() -> None:
    payload = {"a": [1, 2.5, True, None, "s", b"raw", 1 + 2j, (3, 4)], "b": {"c": torch.ones(2)},
               "state": torch.nn.Linear(2, 2).state_dict(), "size": torch.Size([2, 3]),
               "dtype": torch.float64, "device": torch.device("cpu"), "set": {1, 2}}
    assert plain_violation(payload) is None


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 not really a zip"])
def test_a_truncated_or_foreign_file_is_refused(tmp_path, content: bytes) -> None:
    whole = save_checkpoint(tmp_path / "whole.pt", {"weights": torch.randn(64, 64)})
    cut = tmp_path / "cut.pt"
    cut.write_bytes(whole.read_bytes()[:len(whole.read_bytes()) // 2])
    with pytest.raises(TkoopDataError, match=f"{cut}.*corrupt or truncated"):
        load_checkpoint(cut)
    other = tmp_path / "other.pt"
    other.write_bytes(content)
    with pytest.raises(TkoopDataError, match=str(other)):
        load_checkpoint(other)
    torch.save({"weights": torch.zeros(1)}, tmp_path / "bare.pt")  # no envelope
    with pytest.raises(TkoopDataError, match="is not a tkoop checkpoint"):
        load_checkpoint(tmp_path / "bare.pt")


def _linear_dataset(path: pathlib.Path, num: int = 8, length: int = 12) -> TrajectoryDataset:
    g = torch.Generator().manual_seed(0)
    u = torch.randn(num, length, N_ACT, generator=g)
    x = [torch.randn(num, N_STATE, generator=g)]
    for k in range(length - 1):
        x.append(0.9 * x[-1] + u[:, k] @ torch.ones(N_ACT, N_STATE) * 0.1)
    meta = DatasetMeta(kind="initial", robot="linear", terrain="none",
                       state_layout={"dim": N_STATE}, action_dim=N_ACT)
    td = TensorDict(state=torch.stack(x, 1), action=u, batch_size=[num, length])
    ds = TrajectoryDataset.create(path, meta, td[0, 0], capacity=num * length)
    ds.extend(td)
    ds.update_statistics()
    return ds


METHOD_CFG = MethodConfig(latent_dim=7, hidden=8, blocks=1, nndm_hidden=8, dkrl_clusters=2)


@pytest.mark.parametrize("method", METHODS)
def test_a_model_payload_reads_back_to_the_same_model(tmp_path, method: str) -> None:
    ds = _linear_dataset(tmp_path / "data")
    model = build_model(method, N_STATE, N_ACT, METHOD_CFG, dataset_statistics(ds), seed=0)
    path = save_checkpoint(tmp_path / "T0.pt", model_payload(
        method, model, summary={"epochs": 2, "collapses": [], "E_pre": {"1": 0.25}}))
    payload = load_checkpoint(path)
    again = load_model(payload)
    assert type(again) is type(model) and payload["summary"]["E_pre"] == {"1": 0.25}
    want = model.state_dict()
    assert again.state_dict().keys() == want.keys()
    for key, value in want.items():
        assert torch.equal(again.state_dict()[key], value), key


def test_a_partial_training_reads_back_and_resumes(tmp_path) -> None:
    """Optimiser, scheduler, generator and RNG states, history: all plain; the finished
    state a second call returns is the trained model itself."""
    ds = _linear_dataset(tmp_path / "data")
    stats = dataset_statistics(ds)
    make = lambda: build_model("incremental", N_STATE, N_ACT, METHOD_CFG, stats, seed=0)
    loss = lambda model: build_loss("incremental", model, METHOD_CFG)
    cfg = TrainConfig(epochs=2, batch_size=8, seed=1)
    path = tmp_path / "T0.partial.pt"
    trained = train_world_model(make, loss, ds, H, cfg, progress=False, checkpoint=path)
    saved = load_checkpoint(path)
    assert saved["kind"] == "train_world_model" and saved["epoch"] == 2
    assert isinstance(saved["torch_rng"], torch.Tensor)
    assert isinstance(saved["generator"], torch.Tensor)
    assert saved["optimizer"]["state"] and "last_epoch" in saved["scheduler"]
    again = train_world_model(make, loss, ds, H, cfg, progress=False, checkpoint=path)
    assert [r["loss"] for r in again.history] == [r["loss"] for r in trained.history]
    for key, value in trained.model.state_dict().items():
        assert torch.equal(again.model.state_dict()[key], value), key


def _tracked_data(n: int = 3, steps: int = 5) -> TensorDict:
    g = torch.Generator().manual_seed(7)
    return TensorDict(state=torch.randn(n, steps, N_STATE, generator=g),
                      action=torch.randn(n, steps, N_ACT, generator=g),
                      extra=TensorDict(flag=torch.ones(n, steps, 2, dtype=torch.bool),
                                       batch_size=[n, steps, 2]),
                      batch_size=[n, steps])


def _same_tensordict(a: TensorDict, b: TensorDict) -> bool:
    keys = set(a.keys(True, True))
    return a.batch_size == b.batch_size and keys == set(b.keys(True, True)) and all(
        torch.equal(a[k], b[k]) for k in keys) and a["extra"].batch_size == b["extra"].batch_size


def test_a_tensordict_travels_as_plain_tensors(tmp_path) -> None:
    data = _tracked_data()
    path = save_checkpoint(tmp_path / "td.pt", {"data": tensordict_to_plain(data)})
    assert _same_tensordict(tensordict_from_plain(load_checkpoint(path)["data"]), data)


def test_the_tracking_cache_of_an_iteration_reads_back_with_its_tensordict(tmp_path) -> None:
    """``tracking/T{j}.pt``: metrics, the [N, T] data (a TensorDict, rebuilt from plain
    tensors) and valid; an iteration not saved reads as None."""
    data, valid = _tracked_data(), torch.ones(3, 5, dtype=torch.bool)
    metrics = {"T_sur": 4.0, "T_sur_ci": [3.0, 5.0]}
    store = ChainStore(tmp_path / "run")
    assert store.load_tracking(0) is None
    store.save_tracking(0, metrics, data, valid)
    cached = ChainStore(tmp_path / "run").load_tracking(0)
    assert cached["metrics"] == metrics and torch.equal(cached["valid"], valid)
    assert _same_tensordict(cached["data"], data)
    assert set(cached) == {"metrics", "data", "valid"}


def test_a_ppo_training_state_reads_back_into_a_fresh_env(tmp_path, monkeypatch) -> None:
    """``last.pt``'s env physics (a numpy array in the env) and the collector's carried
    TensorDict go through the file as tensors and come back bit for bit."""
    monkeypatch.syspath_prepend(str(ROOT / "recipes" / "ppo"))
    from train import simulation_state_from_plain, simulation_state_to_plain

    from tkoop.rl.ppo import make_env

    env_cfg = load_checkpoint(ROOT / "checkpoints" / "ppo" / "flat-go2" / "policy.pt")[
        "config"]["env"]
    env = make_env(env_cfg, num_envs=2, seed=3)
    td = env.reset()
    td = env.step(td.set("action", torch.full((2, env.action_spec.shape[-1]), 0.1)))["next"]
    state = env.simulation_state()
    path = save_checkpoint(tmp_path / "last.pt", {
        "env": simulation_state_to_plain(state), "carrier": tensordict_to_plain(td.clone())})
    saved = load_checkpoint(path)
    env.close()
    fresh = make_env(env_cfg, num_envs=2, seed=4)
    fresh.load_simulation_state(simulation_state_from_plain(saved["env"]))
    back = fresh.simulation_state()
    fresh.close()
    assert np.array_equal(back["phys"], state["phys"]) and back["phys"].dtype == np.float64
    for key in ("command", "step_count", "last_action", "rng"):
        assert torch.equal(back[key], state[key]), key
    carrier = tensordict_from_plain(saved["carrier"])
    assert carrier.batch_size == td.batch_size
    assert all(torch.equal(carrier[k], td[k]) for k in td.keys(True, True))
    sys.modules.pop("train", None)


def _tracked_checkpoints() -> list[pathlib.Path]:
    try:
        names = subprocess.run(["git", "ls-files", "checkpoints/*.pt", "results/*.pt",
                                "lab/checkpoints/*.pt"],
                               cwd=ROOT, capture_output=True, text=True, check=True
                               ).stdout.split()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        names = [str(p.relative_to(ROOT)) for p in (ROOT / "checkpoints").rglob("*.pt")]
    return [ROOT / name for name in names]


@pytest.mark.parametrize("path", _tracked_checkpoints(),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_committed_checkpoint_reads_under_weights_only(path: pathlib.Path) -> None:
    if path.read_bytes()[:40].startswith(b"version https://git-lfs"):
        pytest.skip(f"{path} is a git-lfs pointer (run git lfs pull)")
    payload = load_checkpoint(path)
    assert plain_violation(payload) is None
    if "actor" in payload and "config" in payload:
        actor, _ = load_walking_policy(str(path))
        assert not actor.training


def test_no_library_code_reads_a_checkpoint_with_the_unrestricted_unpickler() -> None:
    found = [f"{p.relative_to(ROOT)}:{i}" for folder in ("tkoop", "recipes", "scripts")
             for p in (ROOT / folder).rglob("*.py")
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if "weights_only=False" in line]
    assert found == []
