"""Summary over seeds of a suite's reproduction, beside the paper's numbers
(``recipes/reproduce/summarize.py`` is its command line).

Writes ``<folder>/summary.md`` and ``summary.csv``: per row and protocol, T_sur and E_JrPE /
E_JrAE of each seed (with that seed's 95 % bootstrap interval over references), their mean
and standard deviation over seeds, and the paper's value (Table 8 for Flat-Go2, plain
protocol; Table 2 averages Flat-Go2 and Flat-G1); the suites' targets checked (Ours within
10 steps of the paper's T_sur, the paper's order of the methods); and Table 2 at equal
iteration counts (held-out T_sur of every chain at every iteration).
"""

from __future__ import annotations

import json
import pathlib
import statistics

from tkoop.atomic import write_text_atomic
from tkoop.experiment.rows import LABELS
from tkoop.reporting import fall_cells
from tkoop.tables import frame, to_markdown, write_csv

# Tables 6-12 (Flat-ANYmal-D, Flat-A1, Flat-Go2, Rough-Go2, Flat-H1, Flat-G1, Rough-G1):
# E_JrPE, E_JrAE, T_sur per method (in the paper's text each caption follows its table)
PAPER = {
    "flat-anymal-d": {"incremental": (0.0482, 52.998, 193.69), "dkrl": (0.0801, 69.951, 180.57),
                      "dkac": (0.2422, 69.462, 44.602), "dkuc": (0.3137, 47.115, 27.968),
                      "nndm": (0.1841, 75.256, 35.036)},
    "flat-a1": {"incremental": (0.0282, 47.925, 191.37), "dkrl": (0.0482, 70.572, 161.59),
                "dkac": (0.1462, 276.94, 10.892), "dkuc": (0.0382, 69.622, 176.96),
                "nndm": (0.2166, 253.86, 3.828)},
    "flat-go2": {"incremental": (0.0404, 55.878, 185.58), "dkrl": (0.0733, 104.33, 162.45),
                 "dkac": (0.1710, 186.20, 19.512), "dkuc": (0.1328, 89.078, 115.70),
                 "nndm": (0.1716, 203.10, 4.66)},
    "rough-go2": {"incremental": (0.0404, 36.876, 173.30), "dkrl": (0.0760, 72.722, 92.946),
                  "dkac": (0.1648, 91.032, 21.842), "dkuc": (0.1177, 35.616, 82.004),
                  "nndm": (0.1180, 147.10, 28.006)},
    "flat-h1": {"incremental": (0.0185, 12.208, 193.252), "dkrl": (0.1268, 21.474, 76.856),
                "dkac": (0.1951, 32.799, 40.066), "dkuc": (0.1925, 32.036, 71.246),
                "nndm": (0.1105, 31.350, 109.27)},
    "flat-g1": {"incremental": (0.0162, 25.247, 190.11), "dkrl": (0.0860, 55.086, 73.596),
                "dkac": (0.1819, 110.03, 14.040), "dkuc": (0.1579, 44.759, 51.128),
                "nndm": (0.1158, 87.344, 37.418)},
    "rough-g1": {"incremental": (0.0291, 28.881, 157.246), "dkrl": (0.0915, 78.825, 76.478),
                 "dkac": (0.1699, 56.401, 24.224), "dkuc": (0.1503, 35.795, 52.230),
                 "nndm": (0.0905, 94.160, 30.078)},
}
# Ours' root errors in Tables 6-12: E_RPE, E_ROE (a robot that stays up tracks its root)
PAPER_ROOT = {"flat-anymal-d": (0.1645, 0.0411), "flat-a1": (0.0791, 0.0218),
              "flat-go2": (0.1026, 0.0376), "rough-go2": (0.0838, 0.1045),
              "flat-h1": (0.0515, 0.0254), "flat-g1": (0.0746, 0.0403),
              "rough-g1": (0.1684, 0.1161)}
METHODS = {m: LABELS[m] for m in ("incremental", "dkrl", "dkuc", "dkac", "nndm")}
# Table 2 (average of Flat-Go2 and Flat-G1): T_sur
PAPER_TABLE2 = {"incremental_all": 187.8470, "no_dim_increment": 101.1310,
                "no_data_increment": 52.5400}
TABLES = {"flat-anymal-d": 6, "flat-a1": 7, "flat-go2": 8, "rough-go2": 9, "flat-h1": 10,
          "flat-g1": 11, "rough-g1": 12}
WITHIN = 10.0  # the suites' target: Ours' T_sur within 10 steps of the paper's, or above
PROTOCOLS = {"0.0": "plain", "0.5": "push 0.5", "1.0": "push 1.0", "2.0": "push 2.0"}


def mean_sd(values: list[float]) -> str:
    if not values:
        return ""
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.mean(values):.1f} ± {statistics.stdev(values):.1f}"


def targets(suite: str, runs: dict[int, dict]) -> list[str]:
    """The suites' targets, checked (plain protocol): Ours' mean T_sur over seeds within
    ``WITHIN`` steps of the paper's or above, and every pair of methods in the paper's
    order (Tables 6-12), with the seeds where a pair is reversed and, of those, where the two
    95 % intervals do not overlap."""
    paper = PAPER.get(suite, {})
    plain = {m: {s: r["rows"][m]["tracking"]["0.0"] for s, r in runs.items() if m in r["rows"]}
             for m in METHODS}
    plain = {m: v for m, v in plain.items() if v and m in paper}
    if "incremental" not in plain:
        return []
    mean = {m: statistics.mean(x["T_sur"] for x in v.values()) for m, v in plain.items()}
    goal = paper["incremental"][2]
    mine = list(plain["incremental"].values())
    md = ["", f"## Targets (plain protocol, mean over seeds {', '.join(map(str, sorted(runs)))})",
          ""]
    md += survival_target(mine, goal, PAPER_ROOT.get(suite))
    order = sorted(plain, key=lambda m: -paper[m][2])
    shown = lambda ms, v: " > ".join(f"{METHODS[m]} {v[m]:.1f}" for m in ms)
    md.append(f"- The paper's order (Table {TABLES.get(suite, '?')}): "
              f"{shown(order, {m: paper[m][2] for m in order})}; here: "
              f"{shown(sorted(plain, key=lambda m: -mean[m]), mean)}.")
    pairs = [(a, b) for i, a in enumerate(order) for b in order[i + 1:]]
    reversed_ = [(a, b) for a, b in pairs if mean[a] <= mean[b]]
    md.append(f"- Pairs in the paper's order: {len(pairs) - len(reversed_)} of {len(pairs)}."
              if pairs else "- The order needs a second method (the baselines are not in).")
    for a, b in reversed_:
        seeds = [s for s in plain[a] if s in plain[b]]
        flipped = [s for s in seeds if plain[a][s]["T_sur"] <= plain[b][s]["T_sur"]]
        apart = [s for s in flipped if plain[a][s]["T_sur_ci"][1] < plain[b][s]["T_sur_ci"][0]]
        md.append(f"  - **reversed**: {METHODS[a]} {mean[a]:.1f} <= {METHODS[b]} {mean[b]:.1f} "
                  f"(paper {paper[a][2]:.1f} > {paper[b][2]:.1f}), in {len(flipped)} of "
                  f"{len(seeds)} seeds, intervals apart in {len(apart)}.")
    return md


def survival_target(ours: list[dict], goal: float, root: tuple[float, float] | None
                    ) -> list[str]:
    """The target lines of Ours' plain held-out metrics (one dict a seed): within ``WITHIN``
    steps of the paper's T_sur ``goal``, by the paper's T_sur and by the survival counting
    falls alike (a robot on the ground has not survived); beside them the fall share and
    the root errors against the paper's (E_RPE, E_ROE)."""
    t_sur = statistics.mean(m["T_sur"] for m in ours)
    falls = [m for m in ours if "T_sur_or_fall" in m]
    bar = goal - WITHIN
    short = lambda v: "met" if v >= bar else f"not met, {bar - v:.1f} steps short of {bar:.1f}"
    lines = [f"- Ours within {WITHIN:.0f} steps of the paper's T_sur or above: {t_sur:.1f} "
             f"against {goal:.1f}: {short(t_sur)} by the paper's T_sur"]
    if not falls:
        lines[0] += " (these metrics predate the fall metrics: **not judged**)."
        return lines
    with_falls = statistics.mean(m["T_sur_or_fall"] for m in falls)
    both = t_sur >= bar and with_falls >= bar
    lines[0] += (f"; {with_falls:.1f} counting falls: {short(with_falls)}; target "
                 f"**{'met' if both else 'not met'}** (both must meet it).")
    fell = statistics.mean(m["fall_share"] for m in falls)
    lines.append(f"- Ours' robots that fell: {fell:.0%}" + (
        f" [{falls[0]['fall_share_ci'][0]:.0%}, {falls[0]['fall_share_ci'][1]:.0%}]"
        if len(falls) == 1 and "fall_share_ci" in falls[0] else "") + (
        f"; root errors E_RPE {statistics.mean(m['E_RPE'] for m in ours):.4f} "
        f"(paper {root[0]:.4f}), E_ROE {statistics.mean(m['E_ROE'] for m in ours):.4f} "
        f"(paper {root[1]:.4f})." if root else "."))
    return lines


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
    rows = list(dict.fromkeys(r for s in seeds for r in runs[s]["rows"]))  # any seed's
    labels = {r: m["label"] for s in seeds for r, m in runs[s]["rows"].items()}
    md = [f"# {suite}, {first['scale']} scale: {len(seeds)} seed(s) ({', '.join(map(str, seeds))})",
          "", f"{first['eval_references']} held-out references per seed, 200 steps, eps_fail "
          f"{first['eps_fail']}. Per seed: T_sur [95 % bootstrap interval over references]; "
          f"across seeds: mean ± standard deviation. Errors: the paper's all-steps average.", ""]
    header = ["row", "protocol", *[f"T_sur seed {s}" for s in seeds], "T_sur over seeds",
              "E_JrPE over seeds", "E_JrAE over seeds", "paper T_sur", "paper E_JrPE",
              "paper E_JrAE"]
    lines = []
    for row in rows:
        label = labels[row]
        for protocol, name in PROTOCOLS.items():
            per_seed = [runs[s]["rows"].get(row, {}).get("tracking", {}).get(protocol)
                        for s in seeds]
            if not any(per_seed):
                continue
            cells = [f"{m['T_sur']:.1f} [{m['T_sur_ci'][0]:.1f}, {m['T_sur_ci'][1]:.1f}]"
                     if m else "" for m in per_seed]
            present = [m for m in per_seed if m]
            ref = paper.get(row) if protocol == "0.0" else None
            lines.append([label, name, *cells, mean_sd([m["T_sur"] for m in present]),
                          f"{statistics.mean(m['E_JrPE'] for m in present):.4f}",
                          mean_sd([m["E_JrAE"] for m in present]),
                          *((f"{ref[2]:.1f}", f"{ref[0]:.4f}", f"{ref[1]:.1f}") if ref
                            else ("", "", ""))])
    table = frame(header, lines)
    md.append(to_markdown(table))
    write_csv(table, folder / "summary.csv")
    md += targets(suite, runs)
    md += ["", "## Table 2 at equal iteration counts (held-out references, plain protocol)", "",
           f"T_sur of each chain's T(j), seeds {' / '.join(map(str, seeds))} (- where a seed "
           "has no such iteration yet); the paper's Table 2 (average of Flat-Go2 and "
           "Flat-G1): full 187.8, w/o Dim.I. 101.1, w/o Data.I. 52.5.", ""]
    chains = [c for c in ("incremental", "no_dim_increment", "no_data_increment")
              if any(c in runs[s].get("chains", {}) for s in seeds)]
    depth = max((len(runs[s]["chains"][c]["eval_T_sur"]) for c in chains for s in seeds
                 if c in runs[s].get("chains", {})), default=0)
    by_iteration = []
    for chain in chains:
        cells = []
        for j in range(depth):
            values = [runs[s].get("chains", {}).get(chain, {}).get("eval_T_sur", [])
                      for s in seeds]
            cells.append(" / ".join(f"{v[j]:.1f}" if j < len(v) else "-" for v in values))
        by_iteration.append([chain, *cells])
    md.append(to_markdown(frame(["chain", *[f"T({j})" for j in range(depth)]], by_iteration)))
    text = "\n".join(md) + "\n"
    write_text_atomic(folder / "summary.md", text)
    return text


REFERENCE_ROWS = {r: LABELS[r] for r in ("replay", "ppo")}


def falls_table(suites: dict[str, list[dict]]) -> list[str]:
    """Markdown lines: per method and reference row, per suite, the share of robots that fell
    and ``T_sur_or_fall`` (one seed: with its interval; several: mean ± sd), plain protocol,
    held-out references; suites whose metrics predate the fall metrics are left out."""
    with_falls = {s: runs for s, runs in suites.items()
                  if any("T_sur_or_fall" in m.get("tracking", {}).get("0.0", {})
                         for r in runs for m in r["rows"].values())}
    if not with_falls:
        return []
    header = ["row", *[f"{s} fell / T_sur_or_fall" for s in with_falls],
              "average T_sur_or_fall (paper's T_sur)"]
    lines = []
    for method, label in {**METHODS, **REFERENCE_ROWS}.items():
        cells, means, paper = [], [], []
        for suite, runs in with_falls.items():
            plain = [r["rows"][method]["tracking"]["0.0"] for r in runs
                     if method in r["rows"] and "T_sur_or_fall" in
                     r["rows"][method]["tracking"].get("0.0", {})]
            if not plain:
                cells.append("")
                continue
            t = [m["T_sur_or_fall"] for m in plain]
            means.append(statistics.mean(t))
            if method in PAPER.get(suite, {}):
                paper.append(PAPER[suite][method][2])
            if len(plain) == 1:
                cells.append(" / ".join(fall_cells(plain[0])))
            else:
                fell = [m["fall_share"] for m in plain]
                cells.append(f"{statistics.mean(fell):.0%} / {statistics.mean(t):.1f} ± "
                             f"{statistics.stdev(t):.1f}")
        if any(cells):
            over = "" if len(means) == len(with_falls) else \
                f" over {len(means)} of {len(with_falls)} suites"
            lines.append([label, *cells, f"{statistics.mean(means):.1f}" + (
                f" ({statistics.mean(paper):.1f})" if paper else "") + over])
    return ["", "## Falls beside T_sur (not the paper's)", "",
            "The paper's T_sur ends a run on the joint criterion alone (E_JrPE > eps_fail), so a "
            "robot on the ground whose joints follow their targets keeps counting. Here: the "
            "share of robots that fell (base below the spec's fall height or tilted past 60 "
            "degrees; 95 % Wilson interval with one seed) and survival counting those falls too "
            "(`T_sur_or_fall`, with its bootstrap interval), plain protocol, held-out "
            "references; the last column averages it over the suites, beside the paper's "
            "T_sur of the same suites (the paper counts no falls).", "",
            to_markdown(frame(header, lines))]


def _seed_runs(folder: pathlib.Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("seed*/metrics.json"))]


def summarize_suites(root: pathlib.Path, scale: str = "cpu") -> str:
    """Table 1's layout over the suites present under ``root`` (``<suite>/<scale>/seed*/``):
    T_sur and E_JrPE of each method per suite (plain protocol, held-out references; one seed:
    its 95 % bootstrap interval, several: mean ± sd over seeds), the average over those
    suites, and the paper's values of the same suites (Tables 6-12) beside them; then each
    suite's targets (:func:`targets`) with its hand-written ``why.md``, if any."""
    suites = {}
    for folder in sorted(root.glob(f"*/{scale}")):
        runs = _seed_runs(folder)
        if runs:
            suites[folder.parent.name] = runs
    if not suites:
        raise SystemExit(f"no <suite>/{scale}/seed*/metrics.json under {root}")
    header = ["method", *[f"{s} T_sur (paper)" for s in suites], "average T_sur (paper)",
              *[f"{s} E_JrPE (paper)" for s in suites], "average E_JrPE (paper)"]
    lines = []
    for method, label in METHODS.items():
        t_cells, e_cells, t_avg, e_avg, t_paper, e_paper = [], [], [], [], [], []
        for suite, runs in suites.items():
            plain = [r["rows"][method]["tracking"]["0.0"] for r in runs if method in r["rows"]]
            paper = PAPER.get(suite, {}).get(method)
            if not plain:
                t_cells.append("")
                e_cells.append("")
                continue
            t = [m["T_sur"] for m in plain]
            e = [m["E_JrPE"] for m in plain]
            t_avg.append(statistics.mean(t))
            e_avg.append(statistics.mean(e))
            if len(plain) == 1:
                lo, hi = plain[0]["T_sur_ci"]
                t_cell = f"{t[0]:.1f} [{lo:.1f}, {hi:.1f}]"
                lo, hi = plain[0]["E_JrPE_ci"]
                e_cell = f"{e[0]:.4f} [{lo:.4f}, {hi:.4f}]"
            else:
                t_cell = f"{statistics.mean(t):.1f} ± {statistics.stdev(t):.1f}"
                e_cell = f"{statistics.mean(e):.4f} ± {statistics.stdev(e):.4f}"
            if paper:
                t_paper.append(paper[2])
                e_paper.append(paper[0])
            t_cells.append(t_cell + (f" ({paper[2]:.1f})" if paper else ""))
            e_cells.append(e_cell + (f" ({paper[0]:.4f})" if paper else ""))
        if not t_avg:
            continue
        avg = lambda v, d: f"{statistics.mean(v):.{d}f}" if v else ""
        over = "" if len(t_avg) == len(suites) else f" over {len(t_avg)} of {len(suites)} suites"
        lines.append([label, *t_cells, f"{avg(t_avg, 1)} ({avg(t_paper, 1)}){over}", *e_cells,
                      f"{avg(e_avg, 4)} ({avg(e_paper, 4)}){over}"])
    seeds = {s: len(r) for s, r in suites.items()}
    table = frame(header, lines)
    md = [f"# Table 1 over the suites present ({scale} scale)", "",
          "Plain protocol, held-out references, 200 steps. One seed: T_sur [95 % bootstrap "
          "interval over references]; several: mean ± sd over seeds. In brackets: the paper's "
          "value (Tables 6-12); the averages are over the suites listed here only (the paper's "
          "Table 1 averages seven). Seeds per suite: "
          + ", ".join(f"{s} {n}" for s, n in seeds.items()) + ".", "",
          to_markdown(table)]
    md += falls_table(suites)
    md += ["", "## Targets per suite", "",
           f"Checked by `summarize.py` from each suite's `{scale}/seed*/metrics.json`; where a "
           f"target is missed, the why is the suite's own note (`<suite>/{scale}/why.md`, "
           "written from its README's measurements)."]
    for suite, runs in suites.items():
        checked = targets(suite, {int(r["seed"]): r for r in runs})
        md += [line.replace("## Targets", f"### {suite}: targets", 1) for line in checked]
        why = root / suite / scale / "why.md"
        if why.is_file():
            md += ["", why.read_text().strip()]
    text = "\n".join(md) + "\n"
    write_text_atomic(root / "summary.md", text)
    write_csv(table, root / "summary.csv")
    return text

