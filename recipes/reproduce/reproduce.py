"""Reproduces one suite end to end: Tables 1-2, Figures 2-4 (Section 4), one command.

    python recipes/reproduce/reproduce.py                            # Flat-Go2, CPU scale (~1 h)
    python recipes/reproduce/reproduce.py --config-name flat-go2-small   # ~10 min
    python recipes/reproduce/reproduce.py --config-name flat-go2-paper   # the paper's counts
    python recipes/reproduce/reproduce.py seed=1 out_dir=results/flat-go2/cpu-seed1

Stages (each resumable: rerun the same command after an interruption):

1. datasets: D(0) and R-hat from the committed walking policy (``recipes/datasets``), kept
   when they exist;
2. world models: Algorithm 1 (``incremental``) and its two ablations (``no_data_increment``,
   ``no_dim_increment``, sharing its T(0)), and the baselines DKRL, DKAC, DKUC, NNDM trained
   once on the same D(0) (:class:`tkoop.incremental.IncrementalLearner`, one wandb/CSV run
   per method and seed);
3. tracking: every row's selected model, plus the ``replay`` and ``ppo`` reference rows, on
   the held-out references under the plain protocol and the push sweep, and on the
   increment references (plain);
4. outputs in ``out_dir``: ``metrics.json``, ``table.md`` / ``table.csv``, ``kstep.md`` /
   ``kstep.csv`` / ``kstep.png``, ``tracking.png``, ``iterations.csv``.
"""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys
import time

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger

from tkoop.data.dataset import write_json_atomic
from tkoop.errors import TkoopConfigError
from tkoop.incremental import IncrementalConfig, IncrementalLearner
from tkoop.methods import MethodConfig, load_model, model_payload
from tkoop.reporting import (
    plot_joint_tracking,
    plot_kstep,
    write_kstep_table,
    write_tracking_table,
)
from tkoop.rl import load_checkpoint, save_checkpoint
from tkoop.rl.ppo import load_walking_policy
from tkoop.suite import ControlConfig, SuiteRunner, load_suite
from tkoop.tracking import TrackingConfig, ppo_controller, replay_controller
from tkoop.training import TrainConfig

LABELS = {"incremental": "Ours", "incremental_all": "Ours, all increments (no TrackConverge)",
          "no_data_increment": "Ours w/o Data.I.",
          "no_dim_increment": "Ours w/o Dim.I.", "dkrl": "DKRL", "dkac": "DKAC",
          "dkuc": "DKUC", "nndm": "NNDM", "replay": "replay (reference actions)",
          "ppo": "ppo (reference policy)"}
# row -> (model method, data increment, dimension increment, Algorithm 1 iterations?)
ROWS = {"incremental": ("incremental", True, True, True),
        "incremental_all": ("incremental", True, True, True),
        "no_data_increment": ("incremental", False, True, True),
        "no_dim_increment": ("incremental", True, False, True),
        "dkrl": ("dkrl", False, False, False), "dkac": ("dkac", False, False, False),
        "dkuc": ("dkuc", False, False, False), "nndm": ("nndm", False, False, False)}


def build_datasets(cfg: DictConfig, root: pathlib.Path) -> None:
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    if all((data / k / "metadata.json").is_file() for k in ("initial", "references")):
        return
    subprocess.run([sys.executable, str(root / "recipes/datasets/build.py"),
                    f"--config-name={cfg.datasets.config_name}", f"out_dir={data}",
                    f"policy={hydra.utils.to_absolute_path(cfg.policy)}",
                    f"hydra.run.dir={data}/hydra", *cfg.datasets.overrides], check=True)


# config keys that do not change any result: a resumed run may differ in these only
FREE_KEYS = ("rows", "reference_rows", "progress", "threads", "wandb", "out_dir", "hydra")


def check_settings(cfg: DictConfig, runs: pathlib.Path) -> None:
    """Refuses to resume ``runs`` with settings that would change its results (a new model
    size or epoch count would otherwise silently reuse the old checkpoints); adding rows
    is allowed."""
    settings = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items()
                if k not in FREE_KEYS}
    path = runs / "settings.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        changed = sorted(k for k in set(saved) | set(settings) if saved.get(k) != settings.get(k))
        if changed:
            raise TkoopConfigError(
                f"{runs} was made with other settings ({', '.join(changed)} differ); choose "
                f"another out_dir, or delete {runs} to start over")
    write_json_atomic(path, settings)


def loggers_for(cfg: DictConfig, run_dir: pathlib.Path, row: str) -> tuple:
    name = f"{cfg.suite}-{row}-seed{cfg.seed}"
    loggers = [get_logger("csv", logger_name=str(run_dir / "logs"), experiment_name=name)]
    if cfg.wandb.enabled:
        loggers.append(get_logger("wandb", logger_name=str(run_dir / "logs"),
                                  experiment_name=name,
                                  wandb_kwargs={"project": cfg.wandb.project,
                                                "group": cfg.suite, "mode": cfg.wandb.mode,
                                                "config": OmegaConf.to_container(cfg)}))
    return tuple(loggers)


def runner_for(cfg: DictConfig, suite, method: str) -> SuiteRunner:
    return SuiteRunner(suite, method, MethodConfig(**cfg.model), TrainConfig(**cfg.train),
                       TrackingConfig(**cfg.tracking), ControlConfig(**cfg.control),
                       ks=tuple(cfg.ks), progress=bool(cfg.progress),
                       normalization=str(cfg.get("normalization", "current")))


def run_world_models(cfg: DictConfig, suite, runs: pathlib.Path) -> dict:
    learners = {}
    for row in cfg.rows:
        method, data_inc, dim_inc, iterate = ROWS[row]
        inc = IncrementalConfig(latent_dim=int(cfg.model.latent_dim),
                                latent_increment=int(cfg.algorithm.latent_increment),
                                max_iterations=int(cfg.algorithm.max_iterations) if iterate
                                else 0, data_increment=data_inc, dimension_increment=dim_inc,
                                min_improvement=float(cfg.algorithm.min_improvement),
                                patience=(int(cfg.algorithm.max_iterations) + 1
                                          if row == "incremental_all"
                                          else int(cfg.algorithm.patience)))
        runner = runner_for(cfg, suite, method)
        learner = IncrementalLearner(
            runs / row, suite.initial, suite.train_ids, inc, train=runner.train,
            track=runner.track_increment_refs, evaluate=runner.evaluate,
            save_model=lambda model, summary, m=method: model_payload(m, model),
            load_model=load_model, loggers=loggers_for(cfg, runs / row, row), name=row)
        if row != "incremental" and iterate and "incremental" in learners:
            shared = len(learners["incremental"].records) if row == "incremental_all" else 1
            learner.bootstrap(learners["incremental"], iterations=shared)
        start = time.perf_counter()
        learner.run()
        print(f"stage world models / {row}: {len(learner.records)} iteration(s), best T"
              f"({learner.best['iteration']}) ({time.perf_counter() - start:.0f} s this call)")
        learners[row] = learner
    return learners


def run_tracking(cfg: DictConfig, suite, learners: dict, runs: pathlib.Path) -> dict:
    """results[row] = {"eval": {protocol: metrics}, "increment": metrics, "example": ...}"""
    results = {}
    for row in list(cfg.rows) + list(cfg.reference_rows):
        path = runs / "tracking" / f"{row}.pt"
        if path.is_file():
            results[row] = load_checkpoint(path)
            continue
        start = time.perf_counter()
        runner = runner_for(cfg, suite, ROWS.get(row, ("incremental",))[0])
        model, controller = None, None
        if row == "replay":
            controller = replay_controller
        elif row == "ppo":
            controller = ppo_controller(load_walking_policy(
                hydra.utils.to_absolute_path(cfg.policy))[0])
        else:
            model = learners[row].model(learners[row].best["iteration"])
        out = {"eval": {}}
        for push in cfg.protocols:
            tracked = runner.track(model, suite.eval_refs, float(push), controller)
            out["eval"][str(push)] = {k: v for k, v in tracked["metrics"].items()
                                      if k != "per_robot"}
            if float(push) == 0.0:
                out["example"] = (tracked["joint_pos"][0], tracked["ref_joint_pos"][0])
        best = learners[row].best if row in learners else {}
        if "increment_tracking" in best:
            out["increment"] = best["increment_tracking"]
        else:
            tracked = runner.track(model, suite.increment_refs, 0.0, controller)
            out["increment"] = {k: v for k, v in tracked["metrics"].items() if k != "per_robot"}
        out["seconds"] = time.perf_counter() - start
        save_checkpoint(path, out)
        results[row] = out
        print(f"stage tracking / {row}: T_sur held-out plain {out['eval']['0.0']['T_sur']:.1f}, "
              f"increment refs {out['increment']['T_sur']:.1f} ({out['seconds']:.0f} s)")
    return results


def write_outputs(cfg: DictConfig, out: pathlib.Path, suite, learners: dict, results: dict,
                  stage_seconds: dict) -> None:
    title = f"{cfg.suite} ({cfg.scale} scale, seed {cfg.seed}, {suite.eval_refs.shape[0]} " \
            f"held-out refs, eps_fail {suite.eps_fail})"
    table = {row: {f"held-out, push {p}" if float(p) else "held-out, plain": m
                   for p, m in r["eval"].items()} for row, r in results.items()}
    for row, r in results.items():
        table[row]["increment refs, plain"] = r["increment"]
    write_tracking_table(table, out / "table", f"Tracking of R-hat, {title}", LABELS)
    epre = {row: learners[row].best["E_pre"] for row in learners}
    write_kstep_table(epre, list(cfg.ks), out / "kstep",
                      f"k-step prediction error on held-out D(0), {title}", LABELS)
    plot_kstep(epre, list(cfg.ks), out / "kstep.png", f"E_pre(k), {title}", LABELS)
    plot_joint_tracking({row: r["example"] for row, r in results.items()},
                        out / "tracking.png", title, labels=LABELS)
    with open(out / "iterations.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["row", "iteration", "latent_dim", "dataset_steps", "final_loss",
                         "increment_T_sur", "eval_T_sur", *[f"E_pre({k})" for k in cfg.ks],
                         "seconds"])
        for row, learner in learners.items():
            for r in learner.records:
                writer.writerow([row, r["iteration"], r["latent_dim"], r["dataset_steps"],
                                 r["train"]["final_loss"], r.get("increment_T_sur", ""),
                                 r["eval_T_sur"], *[r["E_pre"][str(k)] for k in cfg.ks],
                                 round(r["seconds"], 1)])
    metrics = {"suite": cfg.suite, "scale": cfg.scale, "seed": int(cfg.seed),
               "eps_fail": suite.eps_fail, "eval_references": int(suite.eval_refs.shape[0]),
               "increment_windows": int(suite.increment_refs.shape[0]),
               "stage_seconds": stage_seconds, "rows": {}}
    for row, r in results.items():
        entry = {"tracking": r["eval"], "increment_tracking": r["increment"],
                 "tracking_seconds": r["seconds"]}
        if row in learners:
            best = learners[row].best
            entry.update(selected_iteration=best["iteration"], E_pre=best["E_pre"],
                         latent_dims=[x["latent_dim"] for x in learners[row].records],
                         dataset_steps=[x["dataset_steps"] for x in learners[row].records],
                         increment_T_sur=[x.get("increment_T_sur") for x in
                                          learners[row].records],
                         eval_T_sur=[x["eval_T_sur"] for x in learners[row].records],
                         train_seconds=sum(x["seconds"] for x in learners[row].records))
        metrics["rows"][row] = entry
    write_json_atomic(out / "metrics.json", metrics)


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(int(cfg.threads))
    root = pathlib.Path(__file__).resolve().parents[2]
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    check_settings(cfg, runs)
    seconds = {}
    start = time.perf_counter()
    build_datasets(cfg, root)
    seconds["datasets"] = time.perf_counter() - start
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    suite = load_suite(str(data / "initial"), str(data / "references"),
                       held_out=float(cfg.held_out), eval_references=int(cfg.eval_references),
                       increment_references=cfg.increment_references,
                       increment_offsets=tuple(cfg.increment_offsets), seed=int(cfg.seed),
                       eps_fail=cfg.eps_fail)
    start = time.perf_counter()
    learners = run_world_models(cfg, suite, runs)
    seconds["world_models"] = time.perf_counter() - start
    start = time.perf_counter()
    results = run_tracking(cfg, suite, learners, runs)
    seconds["tracking"] = time.perf_counter() - start
    write_outputs(cfg, out, suite, learners, results, seconds)
    for stage, s in seconds.items():
        print(f"stage {stage}: {s:.0f} s (this call)")
    print(f"results: {out}/table.md, table.csv, kstep.png, tracking.png, metrics.json")
    print(json.dumps({"out_dir": str(out), **{row: r["eval"]["0.0"]["T_sur"]
                                               for row, r in results.items()}}))


if __name__ == "__main__":
    main()
