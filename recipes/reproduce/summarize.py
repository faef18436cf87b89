"""Summary over seeds of a suite's reproduction, beside the paper's numbers.

    python recipes/reproduce/summarize.py results/flat-go2/cpu     # reads seed*/metrics.json

Writes ``<folder>/summary.md`` and ``summary.csv``: per row and protocol, T_sur and E_JrPE /
E_JrAE of each seed (with that seed's 95 % bootstrap interval over references), their mean
and standard deviation over seeds, and the paper's value (Table 8 for Flat-Go2, plain
protocol; Table 2 averages Flat-Go2 and Flat-G1); and Table 2 at equal iteration counts
(held-out T_sur of every chain at every iteration).
"""

from __future__ import annotations

import csv
import json
import pathlib
import statistics
import sys

# Table 8 (Flat-Unitree-Go2): E_JrPE, E_JrAE, T_sur of each method
PAPER = {"flat-go2": {"incremental": (0.0404, 55.878, 185.58), "dkrl": (0.0733, 104.33, 162.45),
                      "dkac": (0.1710, 186.20, 19.512), "dkuc": (0.1328, 89.078, 115.70),
                      "nndm": (0.1716, 203.10, 4.66)}}
# Table 2 (average of Flat-Go2 and Flat-G1): T_sur
PAPER_TABLE2 = {"incremental_all": 187.8470, "no_dim_increment": 101.1310,
                "no_data_increment": 52.5400}
PROTOCOLS = {"0.0": "plain", "0.5": "push 0.5", "1.0": "push 1.0", "2.0": "push 2.0"}


def _mean_sd(values: list[float]) -> str:
    if not values:
        return ""
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.mean(values):.1f} ± {statistics.stdev(values):.1f}"


def summarize(folder: pathlib.Path) -> str:
    runs = {}
    for path in sorted(folder.glob("seed*/metrics.json")):
        metrics = json.loads(path.read_text())
        runs[int(metrics["seed"])] = metrics
    if not runs:
        raise SystemExit(f"no seed*/metrics.json under {folder}: run the reproduction first")
    seeds = sorted(runs)
    first = runs[seeds[0]]
    suite = first["suite"]
    paper = PAPER.get(suite, {})
    rows = list(first["rows"])
    md = [f"# {suite}, {first['scale']} scale: {len(seeds)} seed(s) ({', '.join(map(str, seeds))})",
          "", f"{first['eval_references']} held-out references per seed, 200 steps, eps_fail "
          f"{first['eps_fail']}. Per seed: T_sur [95 % bootstrap interval over references]; "
          f"across seeds: mean ± standard deviation. Errors: the paper's all-steps average.", ""]
    header = ["row", "protocol", *[f"T_sur seed {s}" for s in seeds], "T_sur over seeds",
              "E_JrPE over seeds", "E_JrAE over seeds", "paper T_sur", "paper E_JrPE",
              "paper E_JrAE"]
    lines = []
    for row in rows:
        label = first["rows"][row]["label"]
        for protocol, name in PROTOCOLS.items():
            per_seed = [runs[s]["rows"].get(row, {}).get("tracking", {}).get(protocol)
                        for s in seeds]
            if not any(per_seed):
                continue
            cells = [f"{m['T_sur']:.1f} [{m['T_sur_ci'][0]:.1f}, {m['T_sur_ci'][1]:.1f}]"
                     if m else "" for m in per_seed]
            present = [m for m in per_seed if m]
            ref = paper.get(row) if protocol == "0.0" else None
            lines.append([label, name, *cells, _mean_sd([m["T_sur"] for m in present]),
                          f"{statistics.mean(m['E_JrPE'] for m in present):.4f}",
                          _mean_sd([m["E_JrAE"] for m in present]),
                          *(("%.1f" % ref[2], "%.4f" % ref[0], "%.1f" % ref[1]) if ref
                            else ("", "", ""))])
    md += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(line) + " |" for line in lines]
    with open(folder / "summary.csv", "w", newline="") as handle:
        csv.writer(handle).writerows([header, *lines])
    md += ["", "## Table 2 at equal iteration counts (held-out references, plain protocol)", "",
           "T_sur of each chain's T(j), per seed; the paper's Table 2 (average of Flat-Go2 and "
           "Flat-G1): full 187.8, w/o Dim.I. 101.1, w/o Data.I. 52.5.", ""]
    chains = [c for c in ("incremental", "no_dim_increment", "no_data_increment")
              if c in first.get("chains", {})]
    depth = max((len(first["chains"][c]["eval_T_sur"]) for c in chains), default=0)
    md += ["| chain | " + " | ".join(f"T({j})" for j in range(depth)) + " |",
           "|---|" + "---|" * depth]
    for chain in chains:
        cells = []
        for j in range(depth):
            values = [runs[s]["chains"][chain]["eval_T_sur"][j] for s in seeds
                      if j < len(runs[s]["chains"].get(chain, {}).get("eval_T_sur", []))]
            cells.append(" / ".join(f"{v:.1f}" for v in values))
        md.append(f"| {chain} | " + " | ".join(cells) + " |")
    text = "\n".join(md) + "\n"
    (folder / "summary.md").write_text(text)
    return text


if __name__ == "__main__":
    print(summarize(pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/flat-go2/cpu")))
