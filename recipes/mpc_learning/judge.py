"""The issue's rule over seeds: does a row learned through the MPC beat Ours?

    python recipes/mpc_learning/judge.py results/flat-go2/cpu

Reads ``seed<k>/mpc_learning/metrics.json`` (written by the reproduction's ``mpc_learning``
variant) and, for every learned row, seed and protocol, sets its T_sur and 95 % interval
over references beside Ours' (the ``incremental`` row of the same call). A row **gains**
in a seed and protocol when

    T_sur_ci_low(row) > T_sur_ci_high(Ours)   and   E_JrAE(row) < E_JrAE(Ours)  (plain),

the two intervals apart (the change exceeds both half-widths together) with a lower action
error (E_JrAE of the plain protocol for every protocol). A row meets the target when it
gains under one protocol in every seed, with at least ``--min-seeds`` seeds (3, the issue's
count; fewer give a provisional verdict). Writes ``mpc_learning.md`` and ``mpc_learning.csv``
into the folder (``--out`` elsewhere): a seed-by-seed table and the change over seeds (mean
+- sd; the spread over seeds is the larger noise, ``docs/diagnosis/flat-go2.md``).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics

from tkoop.experiment.compare import row_values, write_report
from tkoop.tables import frame, to_markdown

OURS = "incremental"


def runs_of(folder: pathlib.Path) -> dict[int, dict]:
    """``metrics.json`` of each ``seed<k>/mpc_learning/`` under ``folder``, by seed."""
    runs = {}
    for path in sorted(folder.glob("seed*/mpc_learning/metrics.json")):
        name = path.parent.parent.name[4:]
        if name.isdigit():
            runs[int(name)] = json.loads(path.read_text())
    return runs


def judge(runs: dict[int, dict]) -> list[dict]:
    """One record per learned row, seed and protocol: T_sur of both, the change, the verdict."""
    records = []
    for seed, run in sorted(runs.items()):
        rows = run["rows"]
        if OURS not in rows:
            raise SystemExit(f"seed {seed}: no '{OURS}' row to judge against; run the "
                             f"mpc_learning variant with rows=[{OURS},...]")
        ours = row_values(rows[OURS])
        for name in rows:
            if name == OURS:
                continue
            row = row_values(rows[name])
            for key in [k for k in row if k.startswith("T_sur@") and k in ours]:
                push = key.split("@")[1]
                lo, hi = row[f"T_sur_ci@{push}"] or (None, None)
                ours_ci = ours[f"T_sur_ci@{push}"] or (None, None)
                apart = lo is not None and ours_ci[1] is not None and lo > ours_ci[1]
                lower_action_error = row["E_JrAE"] < ours["E_JrAE"]
                records.append({
                    "seed": seed, "row": name, "label": rows[name].get("label", name),
                    "protocol": push, "T_sur": row[key], "T_sur_ci_low": lo,
                    "T_sur_ci_high": hi, "ours_T_sur": ours[key],
                    "ours_T_sur_ci_low": ours_ci[0], "ours_T_sur_ci_high": ours_ci[1],
                    "change": row[key] - ours[key], "E_JrAE_plain": row["E_JrAE"],
                    "ours_E_JrAE_plain": ours["E_JrAE"], "E_pre(15)": row["E_pre(15)"],
                    "ours_E_pre(15)": ours["E_pre(15)"],
                    "gains": bool(apart and lower_action_error)})
    return records


def report(records: list[dict], seeds: list[int], min_seeds: int = 3) -> str:
    """Markdown: the records seed by seed, then per row and protocol the change over seeds,
    the seeds where the row gains, and the verdict (met, not met, or provisional below
    ``min_seeds`` seeds)."""
    ci = lambda a, b: f" [{a:.1f}, {b:.1f}]" if a is not None else ""
    lines = ["# Learning through the MPC against Ours, seed by seed", "",
             (f"Seeds: {seeds}. T_sur [95 % interval over the held-out references]; a row "
              "gains when its interval lies above Ours' with plain E_JrAE below Ours' "
              "(recipes/mpc_learning/judge.py)."), ""]
    per_seed = [[r["seed"], r["label"], r["protocol"],
                 f"{r['T_sur']:.1f}{ci(r['T_sur_ci_low'], r['T_sur_ci_high'])}",
                 f"{r['ours_T_sur']:.1f}{ci(r['ours_T_sur_ci_low'], r['ours_T_sur_ci_high'])}",
                 f"{r['change']:+.1f}",
                 f"{r['E_JrAE_plain']:.1f} / {r['ours_E_JrAE_plain']:.1f}"
                 if r["protocol"] == "0.0" else "", "**yes**" if r["gains"] else "no"]
                for r in records]
    lines.append(to_markdown(frame(["seed", "row", "protocol", "T_sur", "Ours", "change",
                                    "E_JrAE (row / Ours)", "gains"], per_seed)))
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["row"], r["protocol"]), []).append(r)
    over_seeds = []
    for (_, push), group in groups.items():
        changes = [r["change"] for r in group]
        sd = f" +- {statistics.stdev(changes):.1f}" if len(changes) > 1 else ""
        action = statistics.mean(r["E_JrAE_plain"] - r["ours_E_JrAE_plain"] for r in group)
        gains = sum(r["gains"] for r in group)
        if gains < len(seeds):  # a seed without a gain, or without the row
            verdict = "not met"
        else:
            verdict = ("**met**" if len(seeds) >= min_seeds
                       else f"provisional ({len(seeds)} of {min_seeds} seeds)")
        over_seeds.append([group[0]["label"], push, len(group),
                           f"{statistics.mean(changes):+.1f}{sd}",
                           ", ".join(f"{c:+.1f}" for c in changes), f"{action:+.1f}",
                           f"{gains} of {len(group)}", verdict])
    lines += ["", "Over the seeds (change in T_sur, row minus Ours; E_JrAE change plain):", "",
              to_markdown(frame(["row", "protocol", "seeds", "T_sur change mean +- sd",
                                 "per seed", "E_JrAE change mean", "gains in", "target"],
                                over_seeds))]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> pathlib.Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=pathlib.Path, help="a suite's scale folder, e.g. "
                        "results/flat-go2/cpu")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    parser.add_argument("--min-seeds", type=int, default=3,
                        help="seeds a met target needs (the issue asks for three)")
    args = parser.parse_args(argv)
    runs = runs_of(args.folder)
    if not runs:
        raise SystemExit(f"no seed*/mpc_learning/metrics.json under {args.folder}: run "
                         "recipes/reproduce/reproduce.py +variant=mpc_learning first")
    records = judge(runs)
    if not records:
        raise SystemExit(f"no learned row beside '{OURS}' under {args.folder}: run the "
                         "mpc_learning variant with rows=[incremental,"
                         "incremental_learned_cost,...]")
    text = report(records, sorted(runs), args.min_seeds)
    return write_report((args.out or args.folder) / "mpc_learning", text, records,
                        list(records[0]))


if __name__ == "__main__":
    main()
