"""Tables (markdown + CSV) and figures (PNG) like the paper's, written next to a run.

- :func:`write_tracking_table`: Tables 1, 2 and 8 (seven errors of Appendix E.4 and T_sur
  per row and push protocol);
- :func:`write_kstep_table` and :func:`plot_kstep`: Figures 2 and 4 (E_pre(k) against k);
- :func:`plot_joint_tracking`: Figure 3 (joint trajectories against the reference).
"""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

from tkoop.atomic import savefig_atomic
from tkoop.metrics import METRICS
from tkoop.tables import frame, write_table


def write_tracking_table(results: dict[str, dict[str, dict]], out_stem: pathlib.Path,
                         title: str, labels: dict[str, str] | None = None) -> None:
    """``results[row][protocol] = metrics``; writes ``<out_stem>.md`` and ``.csv``.

    The markdown gives each metric with its 95 % interval (``value [low, high]``) where the
    metrics carry ``<metric>_ci``; the CSV has the value and ``_ci_low`` / ``_ci_high``
    columns, plus the survived-steps averages (``<metric>_survived``), the shares of
    unconverged QP solves and unstable simulations, and the falls beside T_sur
    (:func:`tkoop.tracking.run_extras`: ``fall_share``, ``missed_fall_share``,
    ``T_sur_or_fall`` with its interval)."""
    labels = labels or {}
    keys = [*METRICS, "T_sur", "full_length_rate"]
    extra = [f"{k}_survived" for k in METRICS] + ["qp_unconverged_share", "unstable_share",
                                                  "fall_share", "missed_fall_share",
                                                  "T_sur_or_fall"]
    header = ["row", "protocol"]
    for k in keys:
        header += [k, f"{k}_ci_low", f"{k}_ci_high"]
    header += extra + ["T_sur_or_fall_ci_low", "T_sur_or_fall_ci_high", "fall_share_ci_low",
                       "fall_share_ci_high"]
    csv_rows, md_rows = [], []
    for r, by_protocol in results.items():
        for p, m in by_protocol.items():
            line = [labels.get(r, r), p]
            cells = [labels.get(r, r), p]
            for k in keys:
                ci = m.get(f"{k}_ci") or [float("nan"), float("nan")]
                line += [m[k], ci[0], ci[1]]
                digits = 1 if k == "T_sur" else (2 if k == "full_length_rate" else
                                                 (1 if k == "E_JrAE" else 4))
                cell = f"{m[k]:.{digits}f}"
                if f"{k}_ci" in m:
                    cell += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
                cells.append(cell)
            line += [m.get(k, "") for k in extra] + list(m.get("T_sur_or_fall_ci") or ["", ""])
            line += list(m.get("fall_share_ci") or ["", ""])
            surv = m.get("E_JrPE_survived")
            cells.append("" if surv is None else f"{surv:.4f}")
            cells += fall_cells(m)
            csv_rows.append(line)
            md_rows.append(cells)
    md_header = ["row", "protocol", *METRICS, "T_sur", "full-length share",
                 "E_JrPE (survived steps)", "fell", "T_sur_or_fall"]
    note = ("Errors: the paper's 1/(T J) average over all T steps (robots keep being simulated "
            "after failing); [low, high]: 95 % bootstrap interval over references. Beside "
            "the paper's T_sur (the joint criterion eps_fail alone): the share of robots that "
            "fell (base below the spec's fall height or tilted past 60 degrees; 95 % Wilson "
            "interval) and survival "
            "counting those falls too (T_sur_or_fall, not the paper's).")
    write_table(frame(md_header, md_rows), out_stem, title, note,
                csv_table=frame(header, csv_rows))


def fall_cells(m: dict) -> list[str]:
    """``[fell, T_sur_or_fall [low, high]]`` of one tracking run's metrics, as every table
    shows them beside the paper's T_sur (``"48%"``, ``"61.7 [60.5, 63.0]"``); blank cells
    for metrics older than the fall metrics."""
    if "T_sur_or_fall" not in m:
        return ["", ""]
    ci = m.get("T_sur_or_fall_ci")
    interval = f" [{ci[0]:.1f}, {ci[1]:.1f}]" if ci else ""
    wilson = m.get("fall_share_ci")  # metrics written before it carry the share alone
    fell = f"{m['fall_share']:.0%}" + (f" [{wilson[0]:.0%}, {wilson[1]:.0%}]" if wilson else "")
    return [fell, f"{m['T_sur_or_fall']:.1f}{interval}"]


def write_kstep_table(epre: dict[str, dict], ks: list[int], out_stem: pathlib.Path, title: str,
                      labels: dict[str, str] | None = None) -> None:
    """``epre[row][str(k)] = E_pre(k)``; writes ``<out_stem>.md`` and ``.csv``."""
    labels = labels or {}
    header = ["method"] + [f"E_pre({k})" for k in ks]
    values = [[labels.get(r, r)] + [e[str(k)] for k in ks] for r, e in epre.items()]
    cells = [[line[0], *[f"{v:.4f}" for v in line[1:]]] for line in values]
    write_table(frame(header, cells), out_stem, title, csv_table=frame(header, values))


def plot_kstep(epre: dict[str, dict], ks: list[int], path: pathlib.Path, title: str,
               labels: dict[str, str] | None = None) -> None:
    labels = labels or {}
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for row, e in epre.items():
        ax.plot(ks, [e[str(k)] for k in ks], marker="o", label=labels.get(row, row))
    ax.set_xlabel("prediction horizon k [steps of 20 ms]")
    ax.set_ylabel("E_pre(k) (normalised state)")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=130)
    plt.close(fig)


def plot_joint_tracking(example: dict[str, tuple[torch.Tensor, torch.Tensor]],
                        path: pathlib.Path, title: str, joints: tuple[int, ...] = (1, 2, 7),
                        labels: dict[str, str] | None = None) -> None:
    """``example[row] = (measured, reference)`` joint positions [T, J] of one reference;
    default joints: FL thigh, FL calf, RL thigh on the quadrupeds."""
    labels = labels or {}
    fig, axes = plt.subplots(len(joints), 1, figsize=(8, 2.2 * len(joints)), sharex=True)
    first = next(iter(example.values()))
    for ax, j in zip(axes, joints):
        ax.plot(first[1][:, j].numpy(), "k--", lw=2, label="reference")
        for row, (measured, _) in example.items():
            ax.plot(measured[:, j].numpy(), lw=1, label=labels.get(row, row))
        ax.set_ylabel(f"joint {j} [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("control step (20 ms)")
    fig.suptitle(f"Joint trajectories against the reference, {title}", fontsize=9)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
