"""The reproduction's outputs: tables, figures, ``metrics.json`` and ``iterations.md``."""

from __future__ import annotations

import csv
import pathlib

from omegaconf import DictConfig
from reproduce_rows import LABELS

from tkoop.data.dataset import write_json_atomic
from tkoop.reporting import (
    plot_joint_tracking,
    plot_kstep,
    write_kstep_table,
    write_tracking_table,
)
from tkoop.suite import HeldOutEvaluation


def write_outputs(cfg: DictConfig, out: pathlib.Path, suite, learners: dict, results: dict,
                  stage_seconds: dict) -> None:
    title = f"{cfg.suite} ({cfg.scale} scale, seed {cfg.seed}, {suite.eval_refs.shape[0]} " \
            f"held-out refs, eps_fail {suite.eps_fail})"
    table = {row: {f"held-out, push {p}" if float(p) else "held-out, plain": m
                   for p, m in r["eval"].items()} for row, r in results.items()}
    for row, r in results.items():
        if "increment" in r:
            table[row]["increment refs, plain"] = r["increment"]
    write_tracking_table(table, out / "table", f"Tracking of R-hat, {title}", LABELS)
    epre = {row: r["E_pre"] for row, r in results.items() if r["chain"]}
    write_kstep_table(epre, list(cfg.ks), out / "kstep",
                      f"k-step prediction error on held-out D(0), {title}", LABELS)
    plot_kstep(epre, list(cfg.ks), out / "kstep.png", f"E_pre(k), {title}", LABELS)
    plot_joint_tracking({row: r["example"] for row, r in results.items()},
                        out / "tracking.png", title, labels=LABELS)
    write_iterations(cfg, out, learners, title)
    metrics = {"suite": cfg.suite, "scale": cfg.scale, "seed": int(cfg.seed),
               "robot": suite.robot, "terrain": suite.terrain, "eps_fail": suite.eps_fail, "eval_references": int(suite.eval_refs.shape[0]),
               "increment_windows": int(suite.increment_refs.shape[0]),
               "stage_seconds": stage_seconds, "rows": {}, "chains": {}}
    for row, r in results.items():
        entry = {"label": LABELS[row], "tracking": r["eval"],
                 "increment_tracking": r.get("increment"),
                 "tracking_seconds": r["seconds"]}
        if r["chain"]:
            record = learners[r["chain"]].records[r["iteration"]]
            entry.update(chain=r["chain"], selected_iteration=r["iteration"],
                         latent_dim=record.latent_dim, E_pre=r["E_pre"])
        metrics["rows"][row] = entry
    for name, learner in learners.items():
        evaluations = [HeldOutEvaluation.of(x) for x in learner.records]
        metrics["chains"][name] = {
            "latent_dims": [x.latent_dim for x in learner.records],
            "dataset_steps": [x.dataset_steps for x in learner.records],
            "increment_T_sur": [x.increment_T_sur for x in learner.records],
            "eval_T_sur": [e.T_sur for e in evaluations],
            "eval_T_sur_ci": [e.tracking.get("T_sur_ci") for e in evaluations],
            "train_seconds": sum(x.seconds for x in learner.records)}
    write_json_atomic(out / "metrics.json", metrics)


def write_iterations(cfg: DictConfig, out: pathlib.Path, learners: dict, title: str) -> None:
    """Every chain's every iteration (Table 2 read at equal iteration counts)."""
    header = ["chain", "iteration", "latent_dim", "dataset_steps", "epochs", "final_loss",
              "increment_T_sur", "increment_T_sur_ci", "eval_T_sur", "eval_T_sur_ci",
              "eval_E_JrPE", "eval_E_JrAE", *[f"E_pre({k})" for k in cfg.ks], "seconds"]
    lines = []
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
    with open(out / "iterations.csv", "w", newline="") as handle:
        csv.writer(handle).writerows([header, *lines])
    md = [f"Every iteration of every chain, {title} (eval: held-out references, plain)", "",
          "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(str(v) for v in line) + " |" for line in lines]
    (out / "iterations.md").write_text("\n".join(md) + "\n")
