"""The one-command reproduction at tiny scale: every stage and output, and SIGKILL resume.

Runs ``recipes/reproduce/reproduce.py`` in subprocesses on the real Go2 (committed walking
policy, real MuJoCo tracking, real training), with counts small enough for the test suite.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys

import pytest
from markdown_tables import flat_md

from tkoop.data import file_sha256
from tkoop.errors import TkoopConfigError
from tkoop.experiment.outputs import write_tables
from tkoop.render import load_clips
from tkoop.rl import load_checkpoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = ['datasets.overrides=["initial.num_trajectories=64","initial.num_envs=64",'
        '"initial.length=40","references.num_trajectories=12","references.num_envs=12",'
        '"references.length=120"]',
        "eval_references=4", "increment_offsets=[0,20]", "algorithm.max_iterations=2",
        "algorithm.latent_increment=10", "train.epochs=1", "model.latent_dim=40",
        "model.hidden=32", "model.nndm_hidden=32", "tracking.steps=60", "progress=false",
        "threads=1", "clip.enabled=false"]
OUTPUTS = ("metrics.json", "table.md", "table.csv", "kstep.md", "kstep.csv", "kstep.png",
           "tracking.png", "iterations.csv", "iterations.md")


def _run(out: pathlib.Path, data: pathlib.Path, *extra: str, kill_at: str | None = None,
         script: str = "recipes/reproduce/reproduce.py", config_name: str | None = None,
         tiny: list[str] = TINY) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("TKOOP_KILL_AT", None)
    if kill_at:
        env["TKOOP_KILL_AT"] = kill_at
    name = ["--config-name", config_name] if config_name else []
    if "-m" in extra:  # hydra's flags before the overrides
        name, extra = ["-m", *name], tuple(e for e in extra if e != "-m")
    return subprocess.run([sys.executable, str(ROOT / script), *name,
                           f"out_dir={out}", f"datasets.out_dir={data}",
                           f"hydra.run.dir={out}/hydra", *tiny, *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


def _strip(metrics: dict) -> dict:
    """metrics.json without wall times."""
    if isinstance(metrics, dict):
        return {k: _strip(v) for k, v in metrics.items()
                if "seconds" not in k}
    if isinstance(metrics, list):
        return [_strip(v) for v in metrics]
    return metrics


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> pathlib.Path:
    return tmp_path_factory.mktemp("tiny-data")


def test_reproduction_writes_every_table_and_figure(tmp_path, data_dir) -> None:
    run = _run(tmp_path, data_dir, "protocols=[0.0,1.0]", "clip.enabled=true",
               "clip.width=64", "clip.height=48", "clip.stride=15")
    assert run.returncode == 0, run.stderr[-3000:]
    for name in (*OUTPUTS, "tracking.mp4", "tracking_frame.png", "clip_states.pt"):
        assert (tmp_path / name).is_file(), name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    rows, chains = metrics["rows"], metrics["chains"]
    assert set(rows) == {"incremental", "incremental_t0", "incremental_all",
                         "no_data_increment", "no_dim_increment", "dkrl", "dkac", "dkuc",
                         "nndm", "replay", "ppo"}
    assert chains["incremental"]["latent_dims"] == [40, 50, 60]
    assert chains["no_dim_increment"]["latent_dims"] == [40, 40, 40]
    steps = chains["no_data_increment"]["dataset_steps"]
    assert len(set(steps)) == 1 and chains["incremental"]["dataset_steps"][1] > steps[0]
    # the ablations run as many iterations as Algorithm 1's chain (equal iteration counts)
    assert {len(chains[c]["eval_T_sur"]) for c in ("incremental", "no_data_increment",
                                                   "no_dim_increment")} == {3}
    # Ours is the paper's TrackConverge on its chain (patience 1), worked out by hand
    t = chains["incremental"]["increment_T_sur"]
    expected = 0 if t[1] <= t[0] else (1 if t[2] <= t[1] else 2)
    assert rows["incremental"]["selected_iteration"] == expected
    assert rows["incremental_t0"]["selected_iteration"] == 0
    assert rows["incremental_all"]["selected_iteration"] == 2
    # track_increment_refs: needed. TrackConverge reads every iteration of Ours' chain and
    # D_incre every earlier one; an ablation's last iteration and the baselines go untracked
    assert None not in t
    for chain in ("no_data_increment", "no_dim_increment"):
        assert chains[chain]["increment_T_sur"][2] is None
        assert None not in chains[chain]["increment_T_sur"][:2]
    assert rows["incremental_t0"]["increment_tracking"]["T_sur"] == t[0]
    assert all(rows[r]["increment_tracking"] is None for r in ("dkuc", "nndm", "replay"))
    for row in ("incremental", "dkrl", "nndm"):
        assert set(rows[row]["E_pre"]) == {"1", "3", "6", "9", "12", "15"}
    # every row records the code that made it (its chain's, here this checkout's HEAD)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=False)
    if head.returncode == 0:  # a git checkout
        assert {row["commit"] for row in rows.values()} == {head.stdout.strip()}
        assert (tmp_path / "runs" / "dkrl" / "code.json").is_file()
    for name, row in rows.items():
        assert set(row["tracking"]) == {"0.0", "1.0"}
        for m in row["tracking"].values():
            low, high = m["T_sur_ci"]
            assert low <= m["T_sur"] <= high, name
    # the plain protocol of a chain's row is that iteration's own evaluation, not a rerun
    j = rows["incremental"]["selected_iteration"]
    assert rows["incremental"]["tracking"]["0.0"]["T_sur"] == chains["incremental"][
        "eval_T_sur"][j]
    assert rows["incremental_t0"]["tracking"]["0.0"]["T_sur"] == chains["incremental"][
        "eval_T_sur"][0]
    # the open-loop replay of the reference actions survives far longer than 1-epoch models
    assert rows["replay"]["tracking"]["0.0"]["T_sur"] > 30
    table = flat_md((tmp_path / "table.md").read_text())
    assert "Ours w/o Data.I." in table and "held-out, push 1.0" in table
    assert "increment refs, plain" in table and "Ours, T(0) only" in table
    # the clip: Ours, the best baseline by plain T_sur, replay; plain and the strongest push
    clips = load_clips(tmp_path)
    best = max(("dkrl", "dkac", "dkuc", "nndm"),
               key=lambda r: rows[r]["tracking"]["0.0"]["T_sur"])
    assert [c.protocol for c in clips] == ["plain", "push 1 m/s"]
    assert [r.label for r in clips[0].rows] == ["Ours", rows[best]["label"],
                                                "replay (reference actions)"]
    assert clips[0].num_references == 2 and clips[0].steps == 60
    assert "stage_seconds" in metrics and "clip" in metrics["stage_seconds"]
    # one result file a row and a chain; the tables are a pure function of them
    assert {p.stem for p in (tmp_path / "rows").glob("*.json")} == set(rows)
    assert {p.stem for p in (tmp_path / "chains").glob("*.json")} == set(chains)
    tables = {name: (tmp_path / name).read_text()
              for name in ("table.md", "kstep.md", "iterations.md", "metrics.json")}
    for name in tables:
        (tmp_path / name).unlink()
    write_tables(tmp_path)
    assert {name: (tmp_path / name).read_text() for name in tables} == tables
    logs = list((tmp_path / "runs" / "incremental" / "logs").rglob("*.csv"))
    assert logs, "the CSV log of the incremental run is missing"


def test_sigkilled_reproduction_resumes_to_the_same_result(tmp_path, data_dir) -> None:
    """Killed inside T(0)'s training (after its first of two epochs) and after tracking T(1),
    each time before the result was saved; the resumed run equals an uninterrupted one.
    (The other kill points of Algorithm 1's loop: tests/test_incremental.py, on a linear
    system.)"""
    small = ("rows=[incremental]", "reference_rows=[]", "protocols=[0.0]", "train.epochs=2")
    reference = _run(tmp_path / "a", data_dir, *small)
    assert reference.returncode == 0, reference.stderr[-3000:]
    for kill_at in ("epoch:1", "track:1"):
        killed = _run(tmp_path / "b", data_dir, *small, kill_at=kill_at)
        assert killed.returncode == -signal.SIGKILL, (kill_at, killed.stderr[-2000:])
        if kill_at == "epoch:1":  # T(0) stopped midway, its state kept for the resume
            partial = load_checkpoint(tmp_path / "b/runs/incremental/models/T0.partial.pt")
            assert partial["epoch"] == 1 and partial["epochs"] == 2
    resumed = _run(tmp_path / "b", data_dir, *small)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert _strip(b) == _strip(a)
    inc_a = json.loads((tmp_path / "a/runs/incremental/increments/metadata.json").read_text())
    inc_b = json.loads((tmp_path / "b/runs/incremental/increments/metadata.json").read_text())
    assert inc_b["num_steps"] == inc_a["num_steps"]
    assert [c["sha256"] for c in inc_b["chunks"]] == [c["sha256"] for c in inc_a["chunks"]]


def test_tracking_stopped_between_protocols_resumes_after_the_last_one(tmp_path,
                                                                       data_dir) -> None:
    """SIGKILLed right after the 1 m/s protocol of a row's tracking: the next call keeps
    that protocol (from `<row>.partial.pt`), tracks only 2 m/s, and ends with the metrics
    of an uninterrupted run."""
    rows = ("rows=[dkuc]", "reference_rows=[]", "protocols=[0.0,1.0,2.0]")
    reference = _run(tmp_path / "a", data_dir, *rows)
    assert reference.returncode == 0, reference.stderr[-3000:]
    killed = _run(tmp_path / "b", data_dir, *rows, kill_at="protocol:1.0")
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    partial = load_checkpoint(tmp_path / "b/runs/tracking/dkuc-T0.partial.pt")
    assert sorted(partial["eval"]) == ["0.0", "1.0"]
    resumed = _run(tmp_path / "b", data_dir, *rows)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert not (tmp_path / "b/runs/tracking/dkuc-T0.partial.pt").exists()
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert _strip(b) == _strip(a)


def test_wandb_offline_run_per_method_grouped_by_suite(tmp_path, data_dir) -> None:
    run = _run(tmp_path, data_dir, "rows=[dkuc]", "reference_rows=[]", "protocols=[0.0]",
               "wandb.enabled=true", "wandb.mode=offline", "clip.enabled=true",
               "clip.rows=[dkuc]", "clip.width=48", "clip.height=32", "clip.stride=30")
    assert run.returncode == 0, run.stderr[-3000:]
    # the clip goes to wandb as a video, in a run of its own
    clip_runs = list((tmp_path / "runs" / "clip" / "logs").rglob("offline-run-*"))
    assert clip_runs and list(clip_runs[0].rglob("media/videos/**/*.mp4"))
    dkuc_runs = list((tmp_path / "runs" / "dkuc" / "logs").rglob("offline-run-*"))
    assert not list(dkuc_runs[0].rglob("media/videos/**/*.mp4"))  # not in the DKUC run
    runs = list((tmp_path / "runs" / "dkuc" / "logs").rglob("offline-run-*"))
    assert runs, "no offline wandb run was written"
    record = next(runs[0].glob("run-*.wandb")).read_bytes()
    assert b"flat-go2-dkuc-seed0" in record  # one run per (suite, method, seed)
    assert b"E_pre/1" in record
    assert b"eval_tracking/T_sur" in record
    debug = (runs[0].parent / "debug.log").read_text()
    assert "'suite': 'flat-go2'" in debug
    # the tables' figures, falls included, in a run of the suite and seed
    rows = list((tmp_path / "runs" / "rows" / "logs").rglob("offline-run-*"))
    record = next(rows[0].glob("run-*.wandb")).read_bytes()
    assert b"flat-go2-rows-seed0" in record
    assert b"dkuc/plain/T_sur_or_fall" in record and b"dkuc/plain/fall_share_ci_low" in record


def test_resuming_with_other_settings_is_refused(tmp_path, data_dir) -> None:
    small = ("rows=[nndm]", "reference_rows=[]", "protocols=[0.0]")
    assert _run(tmp_path, data_dir, *small).returncode == 0
    changed = _run(tmp_path, data_dir, *small, "train.epochs=2")
    assert changed.returncode != 0 and "train.epochs differ" in changed.stderr
    # a run made before an option existed (its settings lack the key) resumes: new options
    # default to the old behaviour
    path = tmp_path / "runs" / "settings.json"
    saved = json.loads(path.read_text())
    del saved["train"]["device"]
    path.write_text(json.dumps(saved))
    assert _run(tmp_path, data_dir, *small).returncode == 0
    more_rows = _run(tmp_path, data_dir, "rows=[nndm,dkuc]", "reference_rows=[]",
                     "protocols=[0.0]")
    assert more_rows.returncode == 0, more_rows.stderr[-2000:]
    # a finished run whose model file is corrupt, where a call must read it (its row's
    # result and tracking cache gone): refused by name (its SHA-256 is not its record's),
    # every other file kept
    model = tmp_path / "runs" / "nndm" / "models" / "T0.pt"
    model.write_bytes(model.read_bytes()[:1000])
    (tmp_path / "runs" / "tracking" / "nndm-T0.pt").unlink()
    (tmp_path / "rows" / "nndm.json").unlink()
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and
              "hydra" not in p.parts and "logs" not in p.parts}
    corrupt = _run(tmp_path, data_dir, *small)
    assert corrupt.returncode != 0 and f"{model} is corrupt or was changed" in corrupt.stderr
    assert {p: p.read_bytes() for p in before} == before


@pytest.mark.parametrize("normalization", ["initial", "current"])
def test_normalization_switch(tmp_path, data_dir, normalization) -> None:
    """'initial': every T(j) keeps D(0)'s state statistics; 'current': T(1) takes D(1)'s."""
    import torch

    from tkoop.rl import load_checkpoint

    run = _run(tmp_path, data_dir, "rows=[no_dim_increment]", "reference_rows=[]",
               "protocols=[0.0]", "algorithm.max_iterations=1",
               f"normalization={normalization}")
    assert run.returncode == 0, run.stderr[-3000:]
    models = tmp_path / "runs" / "no_dim_increment" / "models"
    mean = [load_checkpoint(models / f"T{j}.pt")["state_dict"]["normalizer.mean"]
            for j in (0, 1)]
    assert torch.equal(mean[0], mean[1]) == (normalization == "initial")


def test_algorithm1_variant_runs_algorithm_1_alone(tmp_path, data_dir) -> None:
    run = _run(tmp_path, data_dir, "+variant=algorithm1", "algorithm.max_iterations=1")
    assert run.returncode == 0, run.stderr[-3000:]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    rows = metrics["rows"]
    assert list(rows) == ["incremental"] and list(rows["incremental"]["tracking"]) == ["0.0"]
    assert metrics["chains"]["incremental"]["latent_dims"] == [40, 50]


def test_rows_learned_through_the_mpc(tmp_path, data_dir) -> None:
    overrides = ("rows=[incremental,incremental_learned_cost,incremental_control_aware,"
                 "incremental_learned_cost_dagger]", "reference_rows=[]", "protocols=[0.0,1.0]",
                 "mpc_learning.steps=12", "mpc_learning.batch_size=4096",
                 "mpc_learning.lr_model=1e-3", "mpc_learning.demo_stride=8",
                 "mpc_learning.dagger_rounds=1")
    run = _run(tmp_path, data_dir, *overrides)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads((tmp_path / "metrics.json").read_text())["rows"]
    assert rows["incremental_learned_cost"]["label"] == "Ours + learned cost"
    j = rows["incremental"]["selected_iteration"]
    for tuning in ("learned_cost", "control_aware"):
        row = rows[f"incremental_{tuning}"]
        assert row["selected_iteration"] == j and set(row["E_pre"]) == set(
            rows["incremental"]["E_pre"])
        payload = load_checkpoint(tmp_path / "runs" / "mpc_learning" /
                                  f"{tuning}-incremental-T{j}.pt")
        history = payload["history"]
        # the whole demonstration set in every step: the imitation loss must fall
        assert history[-1]["loss_imitation"] < history[0]["loss_imitation"]
        assert (history[-1]["loss_kstep"] is None) == (tuning == "learned_cost")
        # a learned cost leaves T(j) as it is: its record keeps the weights, not the model
        assert (payload["model"] is None) == (tuning == "learned_cost")
    learned = load_checkpoint(tmp_path / "runs" / "mpc_learning" /
                              f"learned_cost-incremental-T{j}.pt")["control"]
    assert len(learned["Q"]) == 35 and learned["S"] > 0  # a diagonal over n', smoothing on
    fixed = load_checkpoint(tmp_path / "runs" / "mpc_learning" /
                            f"control_aware-incremental-T{j}.pt")["control"]
    assert fixed["Q"] == 1.0 and fixed["S"] == 0.0  # the config's weights, model tuned
    # DAgger: a second fit on the references' steps plus the MPC's visited ones, labelled
    dagger = load_checkpoint(tmp_path / "runs" / "mpc_learning" /
                             f"learned_cost-dagger-incremental-T{j}.pt")
    rounds = [[r for r in dagger["history"] if r["round"] == k] for k in (0, 1)]
    assert rounds[0][0]["demonstrations"] < rounds[1][0]["demonstrations"]
    assert "collected_T_sur" not in rounds[0][0] and 0 < rounds[1][0]["collected_T_sur"] <= 60
    assert rounds[0][-1]["loss_imitation"] < rounds[0][0]["loss_imitation"]
    assert dagger["settings"]["dagger_rounds"] == 1 and "dagger_rounds" not in load_checkpoint(
        tmp_path / "runs" / "mpc_learning" / f"learned_cost-incremental-T{j}.pt")["settings"]
    assert dagger["control"]["Q"] != learned["Q"]
    # the learned cost was tracked with: its plain row differs from Ours' (other weights)
    assert rows["incremental_learned_cost"]["tracking"]["0.0"] != rows["incremental"][
        "tracking"]["0.0"]
    # resumed from the records alone (tracking caches gone): the model-less learned-cost
    # record tracks T(j) with its weights again, the same figures as the first call's (the
    # push protocol is tracked anew with the loaded model; plain comes from the record)
    for cache in (tmp_path / "runs" / "tracking").glob("*-incremental-T*.pt"):
        cache.unlink()
    rerun = _run(tmp_path, data_dir, *overrides)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    again = json.loads((tmp_path / "metrics.json").read_text())["rows"]
    for name in ("incremental_learned_cost", "incremental_control_aware"):
        assert again[name]["tracking"] == rows[name]["tracking"]


def test_diagnosis_retrains_an_iteration_on_its_own_data(tmp_path, data_dir) -> None:
    """A retrain row with the chain's own settings rebuilds the chain's model bit for bit
    (so a row that changes one setting isolates that setting); another training seed
    does not."""
    import torch

    run = _run(tmp_path, data_dir, "rows=[incremental]", "reference_rows=[]",
               "protocols=[0.0]", "algorithm.max_iterations=1")
    assert run.returncode == 0, run.stderr[-3000:]
    config = tmp_path / "diagnose-config"
    config.mkdir()
    overrides = [f"out_dir={tmp_path}", f"datasets.out_dir={data_dir}", *TINY,
                 "rows=[incremental]", "algorithm.max_iterations=1"]
    (config / "tiny.yaml").write_text(json.dumps({
        "reproduce_config": "flat-go2", "reproduce_overrides": overrides,
        "out_dir": str(tmp_path / "diagnosis"), "protocols": [0.0], "increment_windows": 4,
        "only": None, "threads": 1,
        "rows": {"t1": {"model": "incremental/models/T1.pt"},
                 "t1_same": {"retrain": {"chain": "incremental", "iteration": 1}},
                 "t1_seed": {"retrain": {"chain": "incremental", "iteration": 1},
                             "overrides": {"train.seed": 1001}},
                 "t0_refit": {"model": "incremental/models/T0.pt",
                              "refit": {"transitions": 1000}}},
        "hydra": {"run": {"dir": str(tmp_path / "diagnosis" / "hydra")}}}))
    diagnose = subprocess.run([sys.executable, str(ROOT / "recipes/diagnose/diagnose.py"),
                               "--config-path", str(config), "--config-name", "tiny"],
                              cwd=ROOT, capture_output=True, text=True, timeout=900,
                              check=False)
    assert diagnose.returncode == 0, diagnose.stderr[-3000:]
    weights = {name: load_checkpoint(tmp_path / "diagnosis" / "models" / f"{name}.pt")[
        "state_dict"] for name in ("t1_same", "t1_seed")}
    chain = load_checkpoint(tmp_path / "runs" / "incremental" / "models" / "T1.pt")["state_dict"]
    assert all(torch.equal(chain[k], weights["t1_same"][k]) for k in chain)
    assert any(not torch.equal(chain[k], weights["t1_seed"][k]) for k in chain)
    rows = {name: json.loads((tmp_path / "diagnosis" / "rows" / f"{name}.json").read_text())
            for name in ("t1", "t1_same", "t1_seed")}
    assert rows["t1_same"]["tracking"] == rows["t1"]["tracking"]
    assert rows["t1_same"]["E_pre"] == rows["t1"]["E_pre"]
    table = flat_md((tmp_path / "diagnosis" / "diagnosis.md").read_text())
    assert "incremental T(1) retrained: train.seed=1001" in table
    # least-squares (A, B) on T(0)'s lift: the best one-step linear map there, so a lower
    # E_pre(1) than the 1-epoch T(0)'s
    t0 = json.loads((tmp_path / "diagnosis" / "rows" / "t0_refit.json").read_text())
    assert "refit by least squares on 1000 transitions" in t0["model"]
    assert t0["E_pre"]["1"] < 0.9 * json.loads((tmp_path / "runs" / "incremental" /
                                                "state.json").read_text())["records"][0][
        "evaluation"]["E_pre"]["1"]


def test_rough_suite_end_to_end_at_tiny_scale(tmp_path) -> None:
    """Rough-Go2's configs (n(0) 535 shrunk, l_D(0), eps_fail 0.12) through every stage on
    the seeded rough ground, with its own committed walking policy (the config's)."""
    data = tmp_path / "data"
    overrides = ('datasets.overrides=["terrain=rough","initial.num_trajectories=32",'
                 '"initial.num_envs=32","initial.length=40","references.num_trajectories=8",'
                 '"references.num_envs=8","references.length=120"]')
    tiny = [o for o in TINY if not o.startswith("datasets.overrides")]
    run = _run(tmp_path, data, overrides, "rows=[incremental,dkuc]", "reference_rows=[replay]",
               "protocols=[0.0]", "algorithm.max_iterations=1", config_name="rough-go2", tiny=tiny)
    assert run.returncode == 0, run.stderr[-3000:]
    for kind in ("initial", "references"):
        meta = json.loads((data / kind / "metadata.json").read_text())
        assert meta["terrain"] == "rough" and meta["robot"] == "go2"
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert (metrics["suite"], metrics["robot"], metrics["terrain"]) == ("rough-go2", "go2",
                                                                         "rough")
    assert metrics["eps_fail"] == pytest.approx(0.12)
    for row in ("incremental", "dkuc", "replay"):
        t_sur = metrics["rows"][row]["tracking"]["0.0"]["T_sur"]
        assert 0 < t_sur <= 60, (row, t_sur)


def test_humanoid_suite_end_to_end_at_tiny_scale(tmp_path) -> None:
    """Flat-H1 (19 joint targets, the humanoid state with its gravity block: 45 + 3 dims,
    H = 24, eps_fail 0.15) through every stage, its data collected by the suite's own committed
    walking policy (the config's, legs-only actor with a gait clock, 50M steps)."""
    data = tmp_path / "data"
    tiny = [o if o != "model.latent_dim=40" else "model.latent_dim=60" for o in TINY]  # > 45
    run = _run(tmp_path, data, "rows=[incremental,dkuc]", "reference_rows=[replay,ppo]",
               "protocols=[0.0]", "algorithm.max_iterations=1", config_name="flat-h1",
               tiny=tiny)
    assert run.returncode == 0, run.stderr[-3000:]
    for kind in ("initial", "references"):
        meta = json.loads((data / kind / "metadata.json").read_text())
        assert (meta["robot"], meta["action_dim"]) == ("h1", 19)
        assert meta["state_layout"]["dim"] == 48
        assert meta["state_layout"]["orientation"] == "gravity"
        policy = ROOT / "checkpoints" / "ppo" / "flat-h1" / "policy.pt"
        assert meta["policy_sha256"] == file_sha256(policy), "not the suite's policy"
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert (metrics["suite"], metrics["robot"]) == ("flat-h1", "h1")
    assert metrics["eps_fail"] == pytest.approx(0.15)
    assert metrics["settings"]["tracking"]["horizon"] == 24
    assert metrics["settings"]["control"]["qp_scaling"] == "jacobi"
    assert metrics["settings"]["tracking"]["cut_at_fall"] is True
    assert metrics["settings"]["algorithm"]["select_on"] == "T_sur_or_fall"
    for row in ("incremental", "dkuc", "replay", "ppo"):  # ppo: 10 joints + gait clock
        plain = metrics["rows"][row]["tracking"]["0.0"]
        assert 0 < plain["T_sur"] <= 60, (row, plain["T_sur"])
        assert all(v == v for v in (plain["E_JrPE"], plain["E_JrAE"])), (row, plain)  # no NaN
        if row not in ("replay", "ppo"):  # the scaled solve, held joints eliminated, converges
            assert plain["qp_unconverged_share"] == 0.0, (row, plain)


def test_clip_rows_that_are_not_run_are_refused_before_the_work(tmp_path, data_dir) -> None:
    run = _run(tmp_path, data_dir, "rows=[incremental]", "reference_rows=[]",
               "clip.enabled=true")
    assert run.returncode != 0
    assert "clip.rows ['replay'] are not among the rows run" in run.stderr
    assert not (tmp_path / "runs" / "incremental").exists()  # nothing was trained


def test_mpc_learning_variant_runs_and_clips_its_own_rows(tmp_path, data_dir) -> None:
    run = _run(tmp_path, data_dir, "+variant=mpc_learning", f"runs_dir={tmp_path}/runs",
               "protocols=[0.0]",
               "mpc_learning.steps=4", "mpc_learning.demo_stride=8", "clip.enabled=true",
               "clip.width=48", "clip.height=32", "clip.stride=20", "clip.references=1")
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads((tmp_path / "metrics.json").read_text())["rows"]
    assert set(rows) == {"incremental", "incremental_learned_cost", "incremental_control_aware"}
    assert (tmp_path / "tracking.mp4").is_file() or (tmp_path / "tracking.gif").is_file()


def test_a_multirun_over_rows_on_the_joblib_launcher_matches_one_process(
        tmp_path, data_dir) -> None:
    """``-m`` over two row sets on ``hydra/launcher=joblib`` (two workers at once, one
    ``out_dir``, each writing its own rows' result files and remaking the tables from all):
    the ablation's job waits for Algorithm 1's T(0), each chain is trained once, and the
    merged rows and chains equal the one-process run's number for number."""
    rows = ("reference_rows=[]", "protocols=[0.0]")
    one = _run(tmp_path / "one", data_dir, "rows=[incremental,no_dim_increment,dkuc]", *rows)
    assert one.returncode == 0, one.stderr[-3000:]
    sweep = _run(tmp_path / "two", data_dir, "-m", "rows=[incremental],[no_dim_increment,dkuc]",
                 "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                 f"hydra.sweep.dir={tmp_path}/sweep", *rows)
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    assert "Joblib.Parallel(n_jobs=2" in sweep.stdout + sweep.stderr
    a = json.loads((tmp_path / "one" / "metrics.json").read_text())
    b = json.loads((tmp_path / "two" / "metrics.json").read_text())
    assert list(b["rows"]) == list(a["rows"])  # in table order, whichever job wrote first
    assert _strip(b["rows"]) == _strip(a["rows"])
    assert _strip(b["chains"]) == _strip(a["chains"])
    assert len(b["calls"]) == 2
    trained = [json.loads((tmp_path / "two" / "runs" / c / "state.json").read_text())
               for c in ("incremental", "no_dim_increment", "dkuc")]
    assert [len(t["records"]) for t in trained] == [3, 3, 1]
    # the same sweep again: every job finds its rows' results and skips them
    files = {p: p.read_bytes() for p in (tmp_path / "two").rglob("*.json")}
    again = _run(tmp_path / "two", data_dir, "-m", "rows=[incremental],[no_dim_increment,dkuc]",
                 "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                 f"hydra.sweep.dir={tmp_path}/sweep-again", *rows)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (again.stdout + again.stderr).count("results exist in") == 2
    assert {p: p.read_bytes() for p in files} == files  # no result, chain or state rewritten


def test_sharded_tracking_gives_the_same_tables_on_worker_processes(tmp_path, data_dir) -> None:
    """The reproduction with its tracking in shards of 2 references: 2 spawned workers write
    the metrics one process writes; where the shards run is free on resume, the shard size
    is not. (Shards against one batch: tests/test_sharded_tracking.py.)"""
    rows = ("rows=[dkuc]", "reference_rows=[replay]", "protocols=[0.0,1.0]",
            "tracking.push_interval_s=0.2")  # kicks within the 60 tracked steps
    shards = ("tracking_shards.references_per_shard=2", "tracking_shards.workers=2")
    metrics = {}
    for backend in ("direct", "process"):
        run = _run(tmp_path / backend, data_dir, *rows, *shards,
                   f"tracking_shards.backend={backend}")
        assert run.returncode == 0, run.stderr[-3000:]
        metrics[backend] = _strip(json.loads((tmp_path / backend / "metrics.json").read_text()))
    assert metrics["direct"]["rows"] == metrics["process"]["rows"]
    run = _run(tmp_path / "direct", data_dir, *rows, *shards, "tracking_shards.backend=process")
    assert run.returncode == 0, run.stderr[-3000:]
    run = _run(tmp_path / "direct", data_dir, *rows)  # the same run in one batch: refused
    assert run.returncode != 0 and "(tracking_shards differ)" in run.stderr


def test_a_later_call_adds_rows_without_the_earlier_models(tmp_path, data_dir) -> None:
    """A row added with a fresh runs dir (a later call, another machine) joins the rows
    already in out_dir; their numbers and iteration lines stay; other settings, or rows
    whose settings were never recorded, are refused before any work."""
    out, common = tmp_path / "out", ("reference_rows=[]", "protocols=[0.0]")
    first = _run(out, data_dir, "rows=[dkuc]", *common, f"runs_dir={tmp_path}/call1")
    assert first.returncode == 0, first.stderr[-3000:]
    a = json.loads((out / "metrics.json").read_text())
    second = _run(out, data_dir, "rows=[dkac]", *common, f"runs_dir={tmp_path}/call2")
    assert second.returncode == 0, second.stderr[-3000:]
    b = json.loads((out / "metrics.json").read_text())
    assert list(b["rows"]) == ["dkac", "dkuc"]  # the tables' order, not the calls'
    assert b["rows"]["dkuc"] == a["rows"]["dkuc"] and b["chains"]["dkuc"] == a["chains"]["dkuc"]
    assert [c["rows"] for c in b["calls"]] == [["dkuc"], ["dkac"]]
    assert b["settings"] == a["settings"] and b["settings"]["model"]["hidden"] == 32
    table = flat_md((out / "table.md").read_text())
    assert "| DKUC | held-out, plain |" in table and "| DKAC | held-out, plain |" in table
    with open(out / "iterations.csv") as handle:
        assert [line.split(",")[0] for line in handle.read().splitlines()[1:]] == ["dkac",
                                                                                 "dkuc"]
    dkuc = json.loads((out / "rows" / "dkuc.json").read_text())
    assert len(dkuc["reference"]) == len(dkuc["example"]) == 60  # tracking.png's joints
    assert dkuc["row"] == a["rows"]["dkuc"]  # written once, by the first call
    again = _run(out, data_dir, "rows=[dkuc]", *common, f"runs_dir={tmp_path}/call1")
    assert again.returncode == 0 and "rows ['dkuc']: results exist" in again.stdout
    # a result file that predates an option (its settings lack the key) joins the tables;
    # one with another value is refused
    older = json.loads((out / "rows" / "dkuc.json").read_text())
    del older["settings"]["normalization"]
    (out / "rows" / "dkuc.json").write_text(json.dumps(older))
    assert set(write_tables(out)["rows"]) == {"dkuc", "dkac"}
    (out / "rows" / "dkuc.json").write_text(json.dumps({**older, "settings": {
        **older["settings"], "seed": 5}}))
    with pytest.raises(TkoopConfigError, match="seed differ"):
        write_tables(out)
    (out / "rows" / "dkuc.json").write_text(json.dumps(dkuc))
    refused = _run(out, data_dir, "rows=[nndm]", *common, "model.gamma=0.9",
                   f"runs_dir={tmp_path}/call3")
    assert refused.returncode != 0 and "model.gamma differ" in refused.stderr
    assert not (tmp_path / "call3").exists()
    (tmp_path / "other").mkdir()  # tables without result files: another layout, refused
    (tmp_path / "other" / "metrics.json").write_text(json.dumps(b))
    refused = _run(tmp_path / "other", data_dir, "rows=[nndm]", *common,
                   f"runs_dir={tmp_path}/call4")
    assert refused.returncode != 0 and "no result files" in refused.stderr
    assert json.loads((tmp_path / "other" / "metrics.json").read_text()) == b


def test_an_ablation_in_a_later_call_starts_from_the_same_t0(tmp_path, data_dir) -> None:
    """Without Algorithm 1's runs, an ablation row retrains Algorithm 1's T(0) alone (not
    its whole chain), which equals the earlier call's; the tables keep that call's
    whole chain."""
    out, common = tmp_path / "out", ("reference_rows=[]", "protocols=[0.0]")
    first = _run(out, data_dir, "rows=[incremental]", *common, f"runs_dir={tmp_path}/one")
    assert first.returncode == 0, first.stderr[-3000:]
    a = json.loads((out / "metrics.json").read_text())
    second = _run(out, data_dir, "rows=[no_dim_increment]", *common,
                  f"runs_dir={tmp_path}/two")
    assert second.returncode == 0, second.stderr[-3000:]
    assert "incremental T(0), shared by the ablations" in second.stdout
    b = json.loads((out / "metrics.json").read_text())
    assert b["chains"]["incremental"] == a["chains"]["incremental"]  # the whole chain
    assert len(json.loads((tmp_path / "two/incremental/state.json").read_text())[
        "records"]) == 1  # only T(0) was trained again
    ours, ablation = a["chains"]["incremental"], b["chains"]["no_dim_increment"]
    assert ablation["latent_dims"] == [40, 40, 40]
    assert ablation["eval_T_sur"][0] == ours["eval_T_sur"][0]
    assert ablation["increment_T_sur"][0] == ours["increment_T_sur"][0]
    assert list(b["rows"]) == ["incremental", "no_dim_increment"]
    with open(out / "iterations.csv") as handle:
        chains = [line.split(",")[0] for line in handle.read().splitlines()[1:]]
    assert chains == ["incremental"] * 3 + ["no_dim_increment"] * 3
