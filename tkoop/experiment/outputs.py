"""The reproduction's outputs: tables, figures, ``metrics.json`` and ``iterations.md``."""

from __future__ import annotations

import csv
import json
import pathlib

import torch
from omegaconf import DictConfig

from tkoop.atomic import atomic_open, write_json_atomic, write_text_atomic
from tkoop.experiment.rows import CHAINS, LABELS, ROWS
from tkoop.experiment.settings import UNKNOWN_CODE, result_settings
from tkoop.reporting import (
    plot_joint_tracking,
    plot_kstep,
    write_kstep_table,
    write_tracking_table,
)
from tkoop.suite import HeldOutEvaluation


def write_outputs(cfg: DictConfig, out: pathlib.Path, suite, learners: dict, results: dict,
                  stage_seconds: dict, earlier: dict | None = None) -> None:
    """Every table and figure of ``out`` from this call's ``results`` and the rows of an
    earlier sitting (``earlier``: its ``metrics.json``, checked by
    :func:`tkoop.experiment.settings.earlier_rows`) that this call did not recompute."""
    earlier = earlier or {}
    title = f"{cfg.suite} ({cfg.scale} scale, seed {cfg.seed}, {suite.eval_refs.shape[0]} " \
            f"held-out refs, eps_fail {suite.eps_fail})"
    rows = {}
    for row, r in results.items():
        entry = {"label": LABELS[row], "tracking": r["eval"],
                 "increment_tracking": r.get("increment"),
                 "tracking_seconds": r["seconds"], **r.get("code", UNKNOWN_CODE)}
        if r["chain"]:
            record = learners[r["chain"]].records[r["iteration"]]
            entry.update(chain=r["chain"], selected_iteration=r["iteration"],
                         latent_dim=record.latent_dim, E_pre=r["E_pre"])
        rows[row] = entry
    report_recomputed(earlier.get("rows", {}), rows)
    rows = in_table_order({**earlier.get("rows", {}), **rows})
    chains = {name: chain_summary(learner) for name, learner in learners.items()}
    chains = {**earlier.get("chains", {}), **chains}

    table = {row: {f"held-out, push {p}" if float(p) else "held-out, plain": m
                   for p, m in r["tracking"].items()} for row, r in rows.items()}
    for row, r in rows.items():
        if r.get("increment_tracking"):
            table[row]["increment refs, plain"] = r["increment_tracking"]
    write_tracking_table(table, out / "table", f"Tracking of R-hat, {title}", LABELS)
    epre = {row: r["E_pre"] for row, r in rows.items() if r.get("E_pre")}
    write_kstep_table(epre, list(cfg.ks), out / "kstep",
                      f"k-step prediction error on held-out D(0), {title}", LABELS)
    plot_kstep(epre, list(cfg.ks), out / "kstep.png", f"E_pre(k), {title}", LABELS)
    examples = write_examples(out / "tracking_example.json", results, keep=rows)
    plot_joint_tracking(in_table_order(examples), out / "tracking.png", title, labels=LABELS)
    write_iterations(cfg, out, learners, title, keep=bool(earlier))
    calls = earlier.get("calls", []) + [{"rows": list(results), "stage_seconds": stage_seconds}]
    metrics = {"suite": cfg.suite, "scale": cfg.scale, "seed": int(cfg.seed),
               "robot": suite.robot, "terrain": suite.terrain, "eps_fail": suite.eps_fail,
               "eval_references": int(suite.eval_refs.shape[0]),
               "increment_windows": int(suite.increment_refs.shape[0]),
               "stage_seconds": stage_seconds, "calls": calls,
               "settings": result_settings(cfg), "rows": rows, "chains": chains}
    write_json_atomic(out / "metrics.json", metrics)
    if cfg.wandb.enabled:
        log_rows(cfg, out, rows)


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
    the reference rows), whichever sitting made them."""
    order = list(ROWS)
    return {row: rows[row] for row in sorted(rows, key=order.index)}


def report_recomputed(earlier: dict, rows: dict) -> None:
    """Prints the rows this call recomputed whose plain T_sur differs from the earlier
    sitting's (same settings, so a difference is non-determinism, e.g. another machine)."""
    for row in sorted(set(earlier) & set(rows)):
        before, now = earlier[row]["tracking"].get("0.0"), rows[row]["tracking"].get("0.0")
        if before and now and before["T_sur"] != now["T_sur"]:
            print(f"warning: row {row} recomputed with the same settings gives held-out "
                  f"T_sur {now['T_sur']:.2f}, the earlier sitting {before['T_sur']:.2f}; the "
                  f"tables now hold this call's")


def chain_summary(learner) -> dict:
    evaluations = [HeldOutEvaluation.of(x) for x in learner.records]
    return {"latent_dims": [x.latent_dim for x in learner.records],
            "dataset_steps": [x.dataset_steps for x in learner.records],
            "increment_T_sur": [x.increment_T_sur for x in learner.records],
            "eval_T_sur": [e.T_sur for e in evaluations],
            "eval_T_sur_ci": [e.tracking.get("T_sur_ci") for e in evaluations],
            "train_seconds": sum(x.seconds for x in learner.records)}


def write_examples(path: pathlib.Path, results: dict, keep: dict) -> dict:
    """``tracking.png``'s data: each row's joint positions [T, J] on the first held-out
    reference and the reference's, kept across sittings in ``path`` (4 decimals, rad) for
    the rows in ``keep``."""
    saved = json.loads(path.read_text()) if path.is_file() else {"rows": {}}
    saved["rows"] = {row: m for row, m in saved["rows"].items() if row in keep}
    for row, r in results.items():
        measured, reference = r["example"]
        saved["rows"][row] = [[round(float(v), 4) for v in step] for step in measured]
        saved["reference"] = [[round(float(v), 4) for v in step] for step in reference]
    write_json_atomic(path, saved, indent=None)
    reference = torch.tensor(saved["reference"])
    return {row: (torch.tensor(m), reference) for row, m in saved["rows"].items()}


def write_iterations(cfg: DictConfig, out: pathlib.Path, learners: dict, title: str,
                     keep: bool = False) -> None:
    """Every chain's every iteration (Table 2 read at equal iteration counts); ``keep``:
    with the lines of the chains an earlier sitting wrote that this call did not run."""
    header = ["chain", "iteration", "latent_dim", "dataset_steps", "epochs", "final_loss",
              "increment_T_sur", "increment_T_sur_ci", "eval_T_sur", "eval_T_sur_ci",
              "eval_E_JrPE", "eval_E_JrAE", *[f"E_pre({k})" for k in cfg.ks], "seconds"]
    lines = []
    if keep and (out / "iterations.csv").is_file():
        with open(out / "iterations.csv", newline="") as handle:
            earlier = list(csv.reader(handle))
        if earlier and earlier[0] == header:
            lines = [line for line in earlier[1:] if line[0] not in learners]
    for name, learner in learners.items():
        for r in learner.records:
            evaluation = HeldOutEvaluation.of(r)
            inc, ev = r.increment_tracking or {}, evaluation.tracking
            fmt_ci = lambda m: "" if "T_sur_ci" not in m else \
                f"[{m['T_sur_ci'][0]:.1f}, {m['T_sur_ci'][1]:.1f}]"
            lines.append([name, r.iteration, r.latent_dim, r.dataset_steps,
                          r.train.get("epochs", ""), f"{r.train['final_loss']:.4f}",
                          f"{inc['T_sur']:.1f}" if inc else "", fmt_ci(inc),
                          f"{ev['T_sur']:.1f}", fmt_ci(ev), f"{ev['E_JrPE']:.4f}",
                          f"{ev['E_JrAE']:.1f}",
                          *[f"{evaluation.E_pre[str(k)]:.4f}" for k in cfg.ks],
                          round(r.seconds, 1)])
    order = list(CHAINS)
    lines.sort(key=lambda line: (order.index(line[0]), int(line[1])))
    with atomic_open(out / "iterations.csv", "w", newline="") as handle:
        csv.writer(handle).writerows([header, *lines])
    md = [f"Every iteration of every chain, {title} (eval: held-out references, plain)", "",
          "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(str(v) for v in line) + " |" for line in lines]
    write_text_atomic(out / "iterations.md", "\n".join(md) + "\n")
