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
from recipe_modules import recipe_module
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


def finished_run(tmp_path: pathlib.Path) -> pathlib.Path:
    """A finished reproduction in ``tmp_path / "out"`` made with seed 99."""
    out = tmp_path / "out"
    (out / "runs" / "incremental" / "models").mkdir(parents=True)
    (out / "rows").mkdir()
    (out / "rows" / "dkuc.json").write_text(json.dumps({"settings": {"seed": 99}, "row": {}}))
    (out / "metrics.json").write_text(json.dumps({"settings": {"seed": 99}, "rows": {}}))
    (out / "runs" / "settings.json").write_text(json.dumps({"seed": 99}))
    (out / "runs" / "incremental" / "models" / "T0.pt").write_bytes(b"model bytes")
    (out / "table.md").write_text("| row |\n")
    return out


def corrupt_policy(tmp_path: pathlib.Path) -> pathlib.Path:
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a checkpoint")
    return bad


def test_refused_resume_leaves_a_finished_run_byte_identical(tmp_path) -> None:
    out = finished_run(tmp_path)
    before = _tree_hashes(out)
    run = _reproduce(tmp_path)
    assert run.returncode != 0 and "other settings (seed" in run.stderr, run.stderr[-2000:]
    assert _tree_hashes(out) == before
    assert not (tmp_path / "data").exists()


def test_corrupt_or_unsafe_policy_is_refused_by_name(tmp_path) -> None:
    bad = corrupt_policy(tmp_path)
    run = _reproduce(tmp_path, f"policy={bad}")
    assert run.returncode != 0 and str(bad) in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "data").exists()


DATASETS_CASES = [
    (["initial.num_trajectories=0"], "initial.num_trajectories = 0"),
    (["collection.backend=bogus"], "collection.backend = 'bogus'"),
    (["terrain=icy"], "terrain = 'icy'"),
    (["references.noise=-0.1"], "references.noise = -0.1"),
]


def _datasets(tmp_path: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "recipes/datasets/build.py"),
                           f"out_dir={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'h'}",
                           *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args,named", DATASETS_CASES)
def test_datasets_recipe_refuses_before_loading_the_policy(tmp_path, args, named) -> None:
    run = _datasets(tmp_path, *args)
    assert run.returncode != 0 and named in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "data").exists()


def test_every_committed_config_passes_its_schema() -> None:
    from omegaconf import OmegaConf

    from tkoop.experiment.configs import load_reproduce_config as load

    for schema, folder in ((ReproduceConfig, ROOT / "recipes/reproduce/config"),
                           (DatasetsConfig, ROOT / "recipes/datasets/config")):
        for path in sorted(folder.glob("*.yaml")):
            check_config(load(path.stem, folder=folder), schema)
    for variant in sorted((ROOT / "recipes/reproduce/config/variant").glob("*.yaml")):
        merged = OmegaConf.merge(load("flat-go2-small"), OmegaConf.load(variant))
        check_config(merged, ReproduceConfig)  # a variant over a suite config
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


# ---- the other recipes: PPO, world models, tracking, rendering, diagnosis, theorem --------

# recipe -> the arguments every call gets: "{tmp}" is the test's folder (a refused call must
# leave no "{tmp}/out"), "{fake}" a folder of dataset metadata alone (fake_inputs)
RECIPES = {
    "ppo/train.py": ["checkpoint.dir={tmp}/out", "hydra.run.dir={tmp}/hydra"],
    "ppo/evaluate.py": [],  # argparse; it writes nothing
    "koopman/train.py": ["out_dir={tmp}/out", "hydra.run.dir={tmp}/hydra"],
    "tracking/track.py": ["out_dir={tmp}/out", "references={fake}/references",
                          "models={tmp}/models", "hydra.run.dir={tmp}/hydra"],
    "tracking/render.py": ["out={tmp}/out/clip.mp4", "hydra.run.dir={tmp}/hydra"],
    "diagnose/diagnose.py": ["out_dir={tmp}/out", "hydra.run.dir={tmp}/hydra"],
    "theorem/theorem.py": ["out_dir={tmp}/out", "hydra.run.dir={tmp}/hydra"],
}
# (recipe, what a user typed, what the error must name): the table of docs/bad-inputs.md
RECIPE_CASES = [
    ("ppo/train.py", ["env.robot=go3"], "env.robot = 'go3'"),
    ("ppo/train.py", ["loss.minibatches=0"], "loss.minibatches = 0"),
    ("ppo/train.py", ["+loss.clip=0.2"], "loss.clip: unknown key"),
    ("ppo/train.py", ["init_from=/nonexistent/policy.pt"], "init_from = /nonexistent/policy.pt"),
    ("ppo/evaluate.py", ["--num-envs", "0"], "--num-envs = 0"),
    ("ppo/evaluate.py", ["--steps", "-5"], "--steps = -5"),
    ("ppo/evaluate.py", ["--terrain", "icy"], "argument --terrain: invalid choice: 'icy'"),
    ("ppo/evaluate.py", ["--checkpoint", "/nonexistent/policy.pt"],
     "--checkpoint = /nonexistent/policy.pt"),
    ("koopman/train.py", ["methods=[incremental,dkrll]"], "methods[1] = 'dkrll'"),
    ("koopman/train.py", ["train.epochs=0"], "train.epochs = 0"),
    ("koopman/train.py", ["+train.lr_decay=0.5"], "train.lr_decay: unknown key"),
    ("koopman/train.py", ["dataset=/nonexistent/initial"], "dataset = /nonexistent/initial"),
    ("tracking/track.py", ["tracking.bounds=box"], "tracking.bounds = 'box'"),
    ("tracking/track.py", ["num_references=0"], "num_references = 0"),
    ("tracking/track.py", ["tracking.steps=500"],
     "tracking.start_index = 20 + tracking.steps = 500"),
    ("tracking/track.py", ["models=/nonexistent/models"], "models = /nonexistent/models"),
    ("tracking/render.py", ["width=8"], "width = 8"),
    ("tracking/render.py", ["stride=0"], "stride = 0"),
    ("tracking/render.py", ["+fps=25"], "fps: unknown key"),
    ("tracking/render.py", ["run=/nonexistent/run"], "run = /nonexistent/run"),
    ("diagnose/diagnose.py", ["increment_windows=0"], "increment_windows = 0"),
    ("diagnose/diagnose.py", ["reproduce_config=flat-go3"], "reproduce_config = flat-go3"),
    ("diagnose/diagnose.py", ["+rows.t9.model=incremental/models/T0.pt",
                              "+rows.t9.overrides={tracking.bound:joint}"],
     "rows.t9.overrides: bad config: tracking.bound: unknown key"),
    ("diagnose/diagnose.py", ["reproduce_overrides=['datasets.out_dir=/nonexistent/data']"],
     "datasets.out_dir of reproduce_config flat-go2 = /nonexistent/data"),
    ("theorem/theorem.py", ["+train.replay_weighting=uniform"],
     "train.replay_weighting = 'uniform'"),
    ("theorem/theorem.py", ["fixed_n=0"], "fixed_n = 0"),
    ("theorem/theorem.py", ["dataset=/nonexistent/initial"], "dataset = /nonexistent/initial"),
    ("theorem/theorem.py", ["dataset={fake}/initial", "ms=[100000]"], "ms[0] = 100000"),
]


def fake_inputs(tmp_path: pathlib.Path) -> pathlib.Path:
    """Dataset folders holding a ``metadata.json`` alone (D(0): 24 trajectories of 101
    states, R: 4 of 241): what the checks that read a dataset's metadata before any work
    see."""
    fake = tmp_path / "fake"
    for kind, count, length in (("initial", 24, 101), ("references", 4, 241)):
        (fake / kind).mkdir(parents=True, exist_ok=True)
        (fake / kind / "metadata.json").write_text(json.dumps({
            "kind": kind, "num_trajectories": count, "num_steps": count * length,
            "chunks": [{"start": 0, "stop": count * length, "sha256": "0" * 64}]}))
    return fake


def _recipe(recipe: str, tmp_path: pathlib.Path, *args: str, python: tuple = ()
            ) -> subprocess.CompletedProcess:
    fake = fake_inputs(tmp_path)
    fill = lambda arg: arg.replace("{tmp}", str(tmp_path)).replace("{fake}", str(fake))
    return subprocess.run(
        [sys.executable, *python, str(ROOT / "recipes" / recipe),
         *map(fill, RECIPES[recipe]), *map(fill, args)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"})


@pytest.mark.parametrize("recipe,args,named", RECIPE_CASES,
                         ids=[f"{r} {' '.join(a)}" for r, a, _ in RECIPE_CASES])
def test_recipe_refuses_before_any_work(tmp_path, recipe, args, named) -> None:
    # -X importtime lists every module imported: the refusal comes before torch is loaded
    run = _recipe(recipe, tmp_path, *args, python=("-X", "importtime"))
    assert run.returncode != 0
    assert named in run.stderr, run.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip() for line in run.stderr.splitlines()
                if line.startswith("import time:")}
    assert not imported & {"torch", "torchrl", "mujoco"}, "refused only after heavy imports"
    assert not (tmp_path / "out").exists()  # nothing was made: no run folder, no outputs


def test_every_recipe_config_passes_its_schema() -> None:
    """Every YAML of every recipe's config folder, its ``defaults`` merged, passes its
    schema (so every key has a field); the diagnosis rows' overrides pass the
    reproduction's."""
    from tkoop.experiment import (
        DiagnoseConfig,
        KoopmanConfig,
        PPOConfig,
        RenderConfig,
        TheoremConfig,
        TrackConfig,
    )
    from tkoop.experiment.configs import load_reproduce_config

    schemas = {"ppo": PPOConfig, "koopman": KoopmanConfig, "tracking": TrackConfig,
               "tracking/render": RenderConfig, "diagnose": DiagnoseConfig,
               "theorem": TheoremConfig}
    checked = []
    for recipe in ("ppo", "koopman", "tracking", "diagnose", "theorem"):
        folder = ROOT / "recipes" / recipe / "config"
        for path in sorted(folder.glob("*.yaml")):
            schema = schemas.get(f"{recipe}/{path.stem}", schemas[recipe])
            check_config(load_reproduce_config(path.stem, folder=folder), schema)
            checked.append(path)
    # a recipe with a config folder has a schema here or in the test above
    assert {p.parent.parent.name for p in (ROOT / "recipes").glob("*/config/*.yaml")} == {
        "ppo", "koopman", "tracking", "diagnose", "theorem", "reproduce", "datasets"}
    assert len(checked) >= 18
    diagnose = recipe_module("diagnose/diagnose.py")
    for path in sorted((ROOT / "recipes/diagnose/config").glob("*.yaml")):
        cfg = load_reproduce_config(path.stem, folder=path.parent)
        base = load_reproduce_config(cfg.reproduce_config, list(cfg.reproduce_overrides))
        check_config(base, ReproduceConfig)
        for row in cfg.rows.values():
            check_config(diagnose.row_config(base, row), ReproduceConfig)


@pytest.mark.parametrize("values,schema,named", [
    ({"loss": {"minibatches": 9}, "env": {"num_envs": 2}, "collector": {"steps_per_env": 4}},
     "PPOConfig", "loss.minibatches = 9 is larger than the batch"),
    ({"optim": {"lr": 1.0}}, "PPOConfig", "lr = 1.0 must lie in [lr_min, lr_max]"),
    ({"env": {"command": {"lin_vel_x": [1.0, -1.0]}}}, "PPOConfig",
     "env.command.lin_vel_x = [1.0, -1.0]"),
    ({"env": {"reward": {"weights": {"track_speed": 1.0}}}}, "PPOConfig", "['track_speed']"),
    ({"methods": [], "reference_rows": []}, "TrackConfig", "nothing to track"),
    ({"methods": ["dkrl"], "clip": {"rows": ["incremental"]}}, "TrackConfig",
     "clip.rows ['incremental'] are not among the rows run"),
    ({"protocols": [2.0]}, "TrackConfig", "lacks 0.0"),
    ({"ks": [1, 3]}, "TheoremConfig", "lacks [15]"),
    ({"rows": {"a": {"model": "T0.pt", "controller": "replay"}}}, "DiagnoseConfig",
     "rows.a: give exactly one of model, controller, retrain"),
    ({"rows": {"a": {"retrain": {"chain": "incremental_v2"}}}}, "DiagnoseConfig",
     "rows.a.retrain.chain = 'incremental_v2'"),
    ({"rows": {"a": {"model": "T0.pt"}}, "only": ["b"]}, "DiagnoseConfig", "only names ['b']"),
    ({"train": {"device": "gpu"}}, "KoopmanConfig", "train.device = 'gpu'"),
])
def test_cross_field_rules(values, schema, named) -> None:
    import tkoop.experiment as experiment

    with pytest.raises(TkoopConfigError) as refused:
        check_config(values, getattr(experiment, schema))
    assert named in str(refused.value)


def test_mirrored_choices_match_their_sources() -> None:
    """The choices tkoop.options copies from modules that load MuJoCo or torch."""
    from tkoop import options
    from tkoop.envs.rewards import GAIT_TERMS, REWARD_TERMS
    from tkoop.robots import ROBOTS, TERRAINS

    assert set(options.ROBOT_NAMES) == set(ROBOTS)
    assert tuple(options.TERRAINS) == tuple(TERRAINS)
    assert tuple(options.REWARD_TERM_NAMES) == tuple(REWARD_TERMS)
    assert tuple(options.GAIT_TERM_NAMES) == tuple(GAIT_TERMS)


def test_the_keys_that_change_no_number_are_marked_in_the_schema() -> None:
    """``FREE_KEYS`` is read from the schema's ``free`` marks, and a run's recorded settings
    are the config without them."""
    from tkoop.experiment.configs import load_reproduce_config
    from tkoop.experiment.settings import FREE_KEYS, result_settings

    assert set(FREE_KEYS) == {"rows", "reference_rows", "progress", "threads", "wandb",
                              "out_dir", "runs_dir", "hydra", "clip", "track_increment_refs",
                              "mpc_learning"}
    settings = result_settings(load_reproduce_config("flat-go2-small"))
    assert not set(FREE_KEYS) & set(settings)
    assert settings["seed"] == 0 and settings["train"]["epochs"] == [50, 40]
