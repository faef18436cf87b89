"""Every recipe input of ``docs/bad-inputs.md`` is refused before any work, naming its key or
file, and a refused call leaves what was already written byte for byte as it was."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from tkoop import TkoopConfigError, TkoopDataError
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.experiment import DatasetsConfig, ReproduceConfig, check_config
from tkoop.robots import get_robot_spec

ROOT = pathlib.Path(__file__).resolve().parents[1]

# (what a user typed, what the error must name): the table of docs/bad-inputs.md
REPRODUCE_CASES = [
    (["--config-name", "flat-go3"], "flat-go3"),
    (["rows=[incremental,bogus_row]"], "rows[1] = 'bogus_row'"),
    (["reference_rows=[ppo,expert]"], "reference_rows[1] = 'expert'"),
    (["protocols=[abc]"], "protocols[0] = 'abc'"),
    (["protocols=[-1.0]"], "protocols[0] = -1.0"),
    (["eval_references=-5"], "eval_references = -5"),
    (["train.epochs=0"], "train.epochs = 0"),
    (["algorithm.patience=0"], "algorithm.patience = 0"),
    (["tracking_shards.backend=bogus", "tracking_shards.references_per_shard=4"],
     "tracking_shards.backend = 'bogus'"),
    (["tracking_shards.references_per_shard=1000"], "references_per_shard = 1000"),
    (["control.qp_scaling=jacobbi"], "control.qp_scaling = 'jacobbi'"),
    (["+control.state_weights={base_tilt:10}"], "base_tilt"),
    (["tracking.bounds=box"], "tracking.bounds = 'box'"),
    (["state_orientation=euler"], "state_orientation = 'euler'"),
    (["train.device=gpu"], "train.device = 'gpu'"),
    (["+bogus_key=1"], "bogus_key: unknown key"),
    (["bogus_key=1"], "bogus_key"),
    (["policy=checkpoints/ppo/none/policy.pt"], "no such walking-policy checkpoint"),
]


def _reproduce(tmp_path: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    name = [] if "--config-name" in args else ["--config-name", "flat-go2-small"]
    return subprocess.run(
        [sys.executable, str(ROOT / "recipes/reproduce/reproduce.py"), *name,
         f"out_dir={tmp_path / 'out'}", f"datasets.out_dir={tmp_path / 'data'}",
         f"hydra.run.dir={tmp_path / 'hydra'}", "threads=1", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"})


@pytest.mark.parametrize("args,named", REPRODUCE_CASES, ids=[" ".join(a) for a, _ in
                                                             REPRODUCE_CASES])
def test_reproduction_refuses_before_any_work(tmp_path, args, named) -> None:
    run = _reproduce(tmp_path, *args)
    assert run.returncode != 0
    assert named in run.stderr + run.stdout, run.stderr[-2000:]
    # nothing was built or written: no datasets, no runs, no tables
    assert not (tmp_path / "data").exists() and not (tmp_path / "out").exists()


def _tree_hashes(folder: pathlib.Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_refused_resume_leaves_a_finished_run_byte_identical(tmp_path) -> None:
    out = tmp_path / "out"
    (out / "runs" / "incremental" / "models").mkdir(parents=True)
    (out / "metrics.json").write_text(json.dumps({"settings": {"seed": 99}, "rows": {}}))
    (out / "runs" / "settings.json").write_text(json.dumps({"seed": 99}))
    (out / "runs" / "incremental" / "models" / "T0.pt").write_bytes(b"model bytes")
    (out / "table.md").write_text("| row |\n")
    before = _tree_hashes(out)
    run = _reproduce(tmp_path)
    assert run.returncode != 0 and "other settings (seed" in run.stderr, run.stderr[-2000:]
    assert _tree_hashes(out) == before
    assert not (tmp_path / "data").exists()


def test_corrupt_or_unsafe_policy_is_refused_by_name(tmp_path) -> None:
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a checkpoint")
    run = _reproduce(tmp_path, f"policy={bad}")
    assert run.returncode != 0 and str(bad) in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize("args,named", [
    (["initial.num_trajectories=0"], "initial.num_trajectories = 0"),
    (["collection.backend=bogus"], "collection.backend = 'bogus'"),
    (["terrain=icy"], "terrain = 'icy'"),
    (["references.noise=-0.1"], "references.noise = -0.1"),
])
def test_datasets_recipe_refuses_before_loading_the_policy(tmp_path, args, named) -> None:
    run = subprocess.run([sys.executable, str(ROOT / "recipes/datasets/build.py"),
                          f"out_dir={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'h'}",
                          *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode != 0 and named in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "data").exists()


def test_every_committed_config_passes_its_schema() -> None:
    from omegaconf import OmegaConf

    def load(folder: pathlib.Path, name: str):
        raw = OmegaConf.load(folder / f"{name}.yaml")
        parts = [load(folder, d) for d in raw.pop("defaults", []) if d != "_self_"]
        return OmegaConf.merge(*parts, raw)

    for schema, folder in ((ReproduceConfig, ROOT / "recipes/reproduce/config"),
                           (DatasetsConfig, ROOT / "recipes/datasets/config")):
        for path in sorted(folder.glob("*.yaml")):
            check_config(load(folder, path.stem), schema)
    with pytest.raises(TkoopConfigError, match="rows and reference_rows are both empty"):
        check_config({"rows": [], "reference_rows": []}, ReproduceConfig)


def _dataset(path: pathlib.Path, state: torch.Tensor) -> TrajectoryDataset:
    spec = get_robot_spec("go2")
    meta = DatasetMeta(kind="initial", robot="go2", terrain="flat",
                       state_layout=spec.state_layout.to_dict(), action_dim=12, scale="test",
                       seed=0, policy_sha256="0" * 64)
    rows = TensorDict(state=state, action=torch.zeros(*state.shape[:2], 12),
                      batch_size=state.shape[:2])
    dataset = TrajectoryDataset.create(path, meta, rows[0, 0], capacity=rows.numel())
    dataset.extend(rows)
    return dataset


def test_dataset_with_nan_states_under_valid_hashes_is_refused(tmp_path) -> None:
    state = torch.randn(3, 5, 35)
    dataset = _dataset(tmp_path / "d", state)
    # another tool writes NaN into the storage and records matching hashes
    dataset.rows.get("state")[4, 0] = float("nan")
    meta_file = tmp_path / "d" / "metadata.json"
    from tkoop.data.dataset import _chunk_sha256

    meta = json.loads(meta_file.read_text())
    for chunk in meta["chunks"]:
        chunk["sha256"] = _chunk_sha256(dataset.rows[chunk["start"]:chunk["stop"]])
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(TkoopDataError, match="NaN or inf"):
        TrajectoryDataset.load(tmp_path / "d")


def test_truncated_dataset_is_refused_by_file(tmp_path) -> None:
    _dataset(tmp_path / "d", torch.randn(2, 4, 35))
    storage = tmp_path / "d" / "storage" / "state.memmap"
    storage.write_bytes(storage.read_bytes()[:100])
    with pytest.raises(TkoopDataError, match="state.memmap is truncated"):
        TrajectoryDataset.load(tmp_path / "d")
