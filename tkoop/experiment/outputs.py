"""The reproduction's outputs: one result file per row and per chain, written once by the
job that made it, and the tables and figures of a run folder as pure functions of those
files (``table``, ``kstep``, ``tracking.png``, ``iterations``, ``metrics.json``)."""

from __future__ import annotations

import json
import os
import pathlib
import time

import torch
from omegaconf import DictConfig

from tkoop.atomic import write_json_atomic
from tkoop.errors import TkoopConfigError
from tkoop.experiment.rows import CHAINS, LABELS, ROWS
from tkoop.experiment.settings import UNKNOWN_CODE, conflicts, file_lock, result_settings
from tkoop.reporting import (
    plot_joint_tracking,
    plot_kstep,
    write_kstep_table,
    write_tracking_table,
)
from tkoop.suite import HeldOutEvaluation
from tkoop.tables import frame, write_table


def run_meta(cfg: DictConfig, suite) -> dict:
    """What every result file of a run repeats: the suite, scale, seed, robot, terrain,
    eps_fail, reference counts and the settings its numbers depend on."""
    return {"suite": cfg.suite, "scale": cfg.scale, "seed": int(cfg.seed),
            "robot": suite.robot, "terrain": suite.terrain, "eps_fail": suite.eps_fail,
            "eval_references": int(suite.eval_refs.shape[0]),
            "increment_windows": int(suite.increment_refs.shape[0]),
            "settings": result_settings(cfg)}


def row_result_path(out: pathlib.Path, row: str) -> pathlib.Path:
    return out / "rows" / f"{row}.json"


def write_outputs(cfg: DictConfig, out: pathlib.Path, suite, learners: dict, results: dict,
                  stage_seconds: dict) -> None:
    """This job's results, each in a file of its own, written once: ``rows/<row>.json`` per
    row tracked (its metrics, E_pre, selected iteration, the first reference's joints for
    ``tracking.png``, the job's stage seconds) and ``chains/<chain>.json`` per chain
    (its summary and every iteration's line). Then every table and figure of ``out``,
    remade from all the result files there (:func:`write_tables`), whichever job wrote
    them."""
    meta = run_meta(cfg, suite)
    job = {"id": f"{time.time_ns()}-{os.getpid()}", "rows": list(results),
           "stage_seconds": stage_seconds, "threads": int(cfg.threads)}  # core-s = s x threads
    for row, r in results.items():
        entry = {"label": LABELS[row], "tracking": r["eval"],
                 "increment_tracking": r.get("increment"),
                 "tracking_seconds": r["seconds"], **r.get("code", UNKNOWN_CODE)}
        if r["chain"]:
            record = learners[r["chain"]].records[r["iteration"]]
            entry.update(chain=r["chain"], selected_iteration=r["iteration"],
                         latent_dim=record.latent_dim, E_pre=r["E_pre"])
        measured, reference = r["example"]
        write_once(row_result_path(out, row), {**meta, "job": job, "row": entry,
                                               "example": _rounded(measured),
                                               "reference": _rounded(reference)})
    for name, learner in learners.items():
        write_once(out / "chains" / f"{name}.json",
                   {**meta, "summary": chain_summary(learner),
                    "iterations": iteration_lines(list(cfg.ks), name, learner)})
    with file_lock(out):  # jobs of one out_dir finishing at once: one remakes after another
        write_tables(out)
    if cfg.wandb.enabled:
        log_rows(cfg, out, {row: json.loads(row_result_path(out, row).read_text())["row"]
                            for row in results})


def write_once(path: pathlib.Path, payload: dict) -> None:
    """A result file is written by the job that made it and never rewritten: a job whose
    result exists leaves it (and says so when its own numbers differ, e.g. another
    machine); delete the file to make it again."""
    if path.is_file():
        old = json.loads(path.read_text())
        before, now = _plain_T_sur(old), _plain_T_sur(payload)
        if before != now:
            print(f"warning: {path} exists (held-out T_sur {before}); this job's {now} is "
                  f"not written: delete the file to replace it")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, payload, indent=None if "example" in payload else 1)


def _plain_T_sur(payload: dict) -> float | None:
    if "row" in payload:
        return payload["row"]["tracking"].get("0.0", {}).get("T_sur")
    return payload["summary"].get("eval_T_sur", [None])[-1]


def _rounded(steps: torch.Tensor) -> list[list[float]]:
    return [[round(float(v), 4) for v in step] for step in steps]


def read_results(out: pathlib.Path) -> tuple[dict, dict, dict]:
    """(meta, rows, chains) of ``out``'s result files: ``rows[row]`` (in table order) and
    ``chains[name]`` as written by :func:`write_outputs`; meta from the first row's file.
    Files made with other settings than the first's are refused (one ``out_dir``, one run)."""
    rows = {p.stem: json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))}
    chains = {p.stem: json.loads(p.read_text())
              for p in sorted((out / "chains").glob("*.json"))}
    if not rows:
        raise TkoopConfigError(f"{out} holds no result files (rows/*.json): run the "
                               f"reproduction into it first")
    first = next(iter(rows.values()))
    for name, payload in [*rows.items(), *chains.items()]:
        changed = conflicts(first["settings"], payload["settings"])
        if changed:  # an option only a newer file records does not count
            raise TkoopConfigError(f"{out}: {name}'s result was made with other settings than "
                                   f"{next(iter(rows))}'s ({', '.join(changed)} differ); one "
                                   f"out_dir holds one run")
    meta = {k: v for k, v in first.items() if k not in ("job", "row", "example", "reference")}
    return meta, in_table_order(rows), {n: chains[n] for n in CHAINS if n in chains}


def write_tables(out: pathlib.Path) -> dict:
    """Every table and figure of ``out``, a pure function of its result files: ``table``
    (every row and protocol with 95 % intervals), ``kstep`` (E_pre(k), table and figure),
    ``tracking.png`` (the first held-out reference), ``iterations`` (every chain's every
    iteration: Table 2 at equal iteration counts) and ``metrics.json``, their index, which
    the summaries and comparisons read. Returns that index."""
    meta, results, chains = read_results(out)
    ks = list(meta["settings"]["ks"])
    title = f"{meta['suite']} ({meta['scale']} scale, seed {meta['seed']}, " \
            f"{meta['eval_references']} held-out refs, eps_fail {meta['eps_fail']})"
    rows = {row: r["row"] for row, r in results.items()}
    table = {row: {f"held-out, push {p}" if float(p) else "held-out, plain": m
                   for p, m in r["tracking"].items()} for row, r in rows.items()}
    for row, r in rows.items():
        if r.get("increment_tracking"):
            table[row]["increment refs, plain"] = r["increment_tracking"]
    write_tracking_table(table, out / "table", f"Tracking of R-hat, {title}", LABELS)
    epre = {row: r["E_pre"] for row, r in rows.items() if r.get("E_pre")}
    write_kstep_table(epre, ks, out / "kstep",
                      f"k-step prediction error on held-out D(0), {title}", LABELS)
    plot_kstep(epre, ks, out / "kstep.png", f"E_pre(k), {title}", LABELS)
    examples = {row: (torch.tensor(r["example"]), torch.tensor(r["reference"]))
                for row, r in results.items() if r.get("example")}
    plot_joint_tracking(examples, out / "tracking.png", title, labels=LABELS)
    write_iterations(out, ks, chains, title)
    jobs = sorted({r["job"]["id"]: r["job"] for r in results.values()}.values(),
                  key=lambda j: j["id"])
    metrics = {**{k: v for k, v in meta.items() if k != "settings"},
               "stage_seconds": jobs[-1]["stage_seconds"],
               "calls": [{"rows": j["rows"], "stage_seconds": j["stage_seconds"]}
                         for j in jobs],
               "settings": meta["settings"], "rows": rows,
               "chains": {name: c["summary"] for name, c in chains.items()}}
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


ROW_METRICS = ("T_sur", "T_sur_or_fall", "fall_share", "E_JrPE", "E_JrAE", "E_RPE", "E_ROE")


def log_rows(cfg: DictConfig, out: pathlib.Path, rows: dict) -> None:
    """The tables' figures in a wandb run of the suite and seed (``<suite>-rows-seed<k>``):
    ``<row>/<protocol>/<metric>`` for the paper's T_sur and the survival counting falls, the
    fall share with its Wilson interval, the joint and root errors, so that a comparison in
    wandb shows whether the robots stayed up."""
    import hydra

    from tkoop.experiment.chains import loggers_for

    runs = pathlib.Path(hydra.utils.to_absolute_path(cfg.runs_dir)) if cfg.get("runs_dir") \
        else out / "runs"
    flat = {}
    for row, r in rows.items():
        for protocol, m in r["tracking"].items():
            name = "plain" if not float(protocol) else f"push{protocol}"
            flat.update({f"{row}/{name}/{k}": float(m[k]) for k in ROW_METRICS if k in m})
            if "fall_share_ci" in m:
                low, high = m["fall_share_ci"]
                flat.update({f"{row}/{name}/fall_share_ci_low": low,
                             f"{row}/{name}/fall_share_ci_high": high})
    for logger in loggers_for(cfg, runs / "rows", "rows"):
        if type(logger).__name__ == "WandbLogger":
            logger.log_metrics(flat, step=0)
            logger.experiment.finish()


def in_table_order(rows: dict) -> dict:
    """``rows`` in the order of :data:`ROWS` (Algorithm 1, its ablations, the baselines,
    the reference rows), whichever job made them."""
    order = list(ROWS)
    return {row: rows[row] for row in sorted(rows, key=order.index)}


def chain_summary(learner) -> dict:
    evaluations = [HeldOutEvaluation.of(x) for x in learner.records]
    return {"latent_dims": [x.latent_dim for x in learner.records],
            "dataset_steps": [x.dataset_steps for x in learner.records],
            "increment_T_sur": [x.increment_T_sur for x in learner.records],
            "eval_T_sur": [e.T_sur for e in evaluations],
            "eval_T_sur_ci": [e.tracking.get("T_sur_ci") for e in evaluations],
            "train_seconds": sum(x.seconds for x in learner.records)}


ITERATION_HEADER = ["chain", "iteration", "latent_dim", "dataset_steps", "epochs",
                    "final_loss", "increment_T_sur", "increment_T_sur_ci", "eval_T_sur",
                    "eval_T_sur_ci", "eval_E_JrPE", "eval_E_JrAE"]


def iteration_lines(ks: list[int], name: str, learner) -> list[list]:
    """One line per iteration of chain ``name`` (:data:`ITERATION_HEADER`, then E_pre(k)
    for ``ks`` and the iteration's seconds)."""
    fmt_ci = lambda m: "" if "T_sur_ci" not in m else \
        f"[{m['T_sur_ci'][0]:.1f}, {m['T_sur_ci'][1]:.1f}]"
    lines = []
    for r in learner.records:
        evaluation = HeldOutEvaluation.of(r)
        inc, ev = r.increment_tracking or {}, evaluation.tracking
        lines.append([name, r.iteration, r.latent_dim, r.dataset_steps,
                      r.train.get("epochs", ""), f"{r.train['final_loss']:.4f}",
                      f"{inc['T_sur']:.1f}" if inc else "", fmt_ci(inc),
                      f"{ev['T_sur']:.1f}", fmt_ci(ev), f"{ev['E_JrPE']:.4f}",
                      f"{ev['E_JrAE']:.1f}", *[f"{evaluation.E_pre[str(k)]:.4f}" for k in ks],
                      round(r.seconds, 1)])
    return lines


def write_iterations(out: pathlib.Path, ks: list[int], chains: dict, title: str) -> None:
    """``iterations.csv`` / ``.md``: every chain's every iteration (Table 2 read at equal
    iteration counts), from the chains' result files."""
    header = [*ITERATION_HEADER, *[f"E_pre({k})" for k in ks], "seconds"]
    lines = [line for c in chains.values() for line in c["iterations"]]
    write_table(frame(header, lines), out / "iterations",
                f"Every iteration of every chain, {title} (eval: held-out references, plain)")
