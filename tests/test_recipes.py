"""Smoke runs of the recipes chained at tiny scale: PPO -> datasets -> world models."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import pytest
import torch
from markdown_tables import flat_md
from recipe_modules import recipe_module

from tkoop.data import TrajectoryDataset
from tkoop.methods import load_model
from tkoop.render import load_clips
from tkoop.rl import load_checkpoint
from tkoop.robots import get_robot_spec

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _run(script: str, *overrides: str) -> str:
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / script), *overrides],
                         check=True, capture_output=True, text=True)
    return out.stdout


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    root = tmp_path_factory.mktemp("pipeline")
    _run("ppo/train.py", "env.num_envs=16", "collector.total_frames=768",
         f"checkpoint.dir={root}/ppo", "logger.backend=", "threads=1",
         f"hydra.run.dir={root}/ppo/hydra")
    _run("datasets/build.py", f"policy={root}/ppo/policy.pt", f"out_dir={root}/data",
         "initial.num_trajectories=24", "initial.num_envs=24", "initial.length=30",
         "references.num_trajectories=4", "references.num_envs=4", "references.length=40",
         f"hydra.run.dir={root}/data/hydra")
    return root


def test_datasets_recipe_builds_d0_and_r(pipeline: pathlib.Path) -> None:
    layout = get_robot_spec("go2").state_layout.to_dict()
    initial = TrajectoryDataset.load(pipeline / "data" / "initial", robot="go2",
                                     state_layout=layout)
    refs = TrajectoryDataset.load(pipeline / "data" / "references", robot="go2")
    assert initial.num_trajectories == 24 and len(initial) == 24 * 31
    assert initial.meta.capacity == 4 * 24 * 31  # room for D_incre
    assert refs.num_trajectories == 4 and len(refs) == 4 * 41
    noise = refs.rows["state_noisy"] - refs.rows["state"]
    assert noise.abs().max() <= 0.05 + 1e-6 and refs.meta.extra["noise_seed"] == 7
    assert initial.meta.policy_sha256 and len(initial.meta.state_mean) == 35


def test_koopman_recipe_trains_every_method(pipeline: pathlib.Path) -> None:
    out = pipeline / "koopman"
    stdout = _run("koopman/train.py", f"dataset={pipeline}/data/initial", f"out_dir={out}",
                  "train.epochs=2", "model.latent_dim=48", "model.hidden=32",
                  "model.nndm_hidden=32", "held_out=0.25", "logger.backend=",
                  f"hydra.run.dir={out}/hydra")
    result = json.loads(stdout.strip().splitlines()[-1])
    for method in ("incremental", "dkrl", "dkac", "dkuc", "nndm"):
        errors = result[method]
        assert list(errors) == ["1", "3", "6", "9", "12", "15"]
        payload = load_checkpoint(out / "models" / f"{method}.pt")
        model = load_model(payload)
        x0, u = torch.randn(2, 35), torch.randn(2, 3, 12)
        assert model.predict_states(x0, u).shape == (2, 3, 35)
    for name in ("kstep.md", "kstep.csv", "kstep.png", "metrics.json"):
        assert (out / name).is_file()
    assert "| DKRL |" in flat_md((out / "kstep.md").read_text())


def test_tracking_recipe_writes_the_table(pipeline: pathlib.Path) -> None:
    models = pipeline / "koopman" / "models"
    if not models.is_dir():  # the koopman test trains them; run it first when alone
        _run("koopman/train.py", f"dataset={pipeline}/data/initial",
             f"out_dir={pipeline}/koopman", "train.epochs=1", "model.latent_dim=48",
             "model.hidden=32", "model.nndm_hidden=32", "held_out=0.25", "logger.backend=",
             f"hydra.run.dir={pipeline}/koopman/hydra")
    out = pipeline / "tracking"
    stdout = _run("tracking/track.py", f"references={pipeline}/data/references",
                  f"models={models}", f"policy={pipeline}/ppo/policy.pt", f"out_dir={out}",
                  "num_references=3", "protocols=[0.0,2.0]", "tracking.steps=12",
                  "tracking.start_index=2", "tracking.horizon=4", "tracking.push_interval_s=0.1",
                  "nndm.horizon=3", "nndm.num_candidates=8", "clip.width=64", "clip.height=48",
                  "clip.stride=6", f"hydra.run.dir={out}/hydra")
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert set(summary) >= {"incremental", "dkrl", "dkac", "dkuc", "nndm", "replay", "ppo"}
    metrics = json.loads((out / "metrics.json").read_text())["rows"]
    for row in metrics.values():
        for m in row.values():  # every figure carries its bootstrap interval
            assert m["T_sur_ci"][0] <= m["T_sur"] <= m["T_sur_ci"][1]
            assert m["E_JrPE_ci"][0] <= m["E_JrPE"] <= m["E_JrPE_ci"][1]
    assert set(metrics["ppo"]) == {"0.0", "2.0"}
    for name in ("table.md", "table.csv", "tracking.png", "tracking.mp4", "tracking_frame.png"):
        assert (out / name).is_file()
    # the clip holds the evaluation's own first robots; render.py replays it without a sim
    clips = load_clips(out)
    assert [c.protocol for c in clips] == ["plain", "push 2 m/s"]
    assert clips[0].rows[-1].label == "replay (reference actions)" and len(clips[0].rows) == 3
    rendered = json.loads(_run("tracking/render.py", f"run={out}", "width=32", "height=24",
                               "stride=12", f"out={out}/again.mp4").strip().splitlines()[-1])
    assert rendered["clips"] == 2 and (out / "again.mp4").is_file()
    assert (out / "again_frame.png").is_file()


def test_theorem_recipe_sweeps_m_and_n(pipeline: pathlib.Path) -> None:
    """Figure 7's two sweeps at tiny scale: each point trains its own model on the first m
    transitions (whole trajectories), a point shared by both sweeps is trained once, the
    measured points resume without their models (and only with the same settings), and an
    m beyond the training split is refused."""
    first_transitions = recipe_module("theorem/theorem.py").first_transitions

    out = pipeline / "theorem"
    common = [f"dataset={pipeline}/data/initial", f"out_dir={out}", "held_out=0.25",
              "model.hidden=32", "train.epochs=1", "train.minibatches_per_epoch=3",
              "progress=false", "threads=1", f"hydra.run.dir={out}/hydra"]
    stdout = _run("theorem/theorem.py", "--config-name", "flat-go2", "ms=[60,300]",
                  "fixed_n=48", "fixed_m=300", "ns=[40,48]", *common)
    assert json.loads(stdout.strip().splitlines()[-1])["points"] == 4
    rows = (out / "theorem.csv").read_text().strip().splitlines()
    assert rows[0].startswith("sweep,m,n,E_pre(1)") and len(rows) == 5
    assert [r.split(",")[:3] for r in rows[1:]] == [["m", "60", "48"], ["m", "300", "48"],
                                                   ["n", "300", "40"], ["n", "300", "48"]]
    assert rows[2].split(",")[3:] == rows[4].split(",")[3:]  # the shared point, trained once
    assert sorted(p.name for p in (out / "models").iterdir()) == [
        "m300_n40.pt", "m300_n48.pt", "m60_n48.pt"]
    assert load_checkpoint(out / "models" / "m60_n48.pt")["summary"]["trajectories"] == 2
    assert (out / "theorem.png").is_file() and "| m | 60 | 48 |" in flat_md(
        (out / "theorem.md").read_text())
    # a later sitting without the models goes on from points.json: nothing is retrained
    csv_before = (out / "theorem.csv").read_text()
    shutil.rmtree(out / "models")
    _run("theorem/theorem.py", "--config-name", "flat-go2", "ms=[60,300]",
         "fixed_n=48", "fixed_m=300", "ns=[40,48]", *common)
    assert (out / "theorem.csv").read_text() == csv_before
    assert not any((out / "models").iterdir())
    points = json.loads((out / "points.json").read_text())
    assert sorted(points["points"]) == ["m300_n40", "m300_n48", "m60_n48"]
    with pytest.raises(subprocess.CalledProcessError) as refused:  # other settings: refused
        subprocess.run([sys.executable, str(ROOT / "recipes" / "theorem" / "theorem.py"),
                        "--config-name", "flat-go2", "ms=[60]", "fixed_n=48", "ns=[]",
                        *common, "train.lr=0.002"], check=True, capture_output=True, text=True)
    assert "measured with other settings (['train'] differ)" in refused.value.stderr
    data = TrajectoryDataset.load(pipeline / "data" / "initial")
    ids = torch.arange(data.num_trajectories)
    assert len(first_transitions(data, ids, 31)) == 2  # 30 transitions per trajectory
    from tkoop.errors import TkoopConfigError

    with pytest.raises(TkoopConfigError, match="transitions asked for"):
        first_transitions(data, ids[:2], 61)
