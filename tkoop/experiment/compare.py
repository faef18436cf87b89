"""Two reproductions side by side, row by row and seed by seed (one change between them);
``recipes/reproduce/compare.py`` is its command line:

    python recipes/reproduce/compare.py lab/results/flat-go2/archive/cpu-epochs-24-19-14 \\
        results/flat-go2/cpu

Reads ``seed*/metrics.json`` of both folders and writes ``comparison.md`` and
``comparison.csv`` into the second (``--out`` elsewhere): for every seed and row the two
have in common, T_sur under each protocol with its 95 % interval over references, E_JrPE and
E_JrAE (plain) and E_pre(1) / E_pre(15), then the mean over those seeds of the change
(second minus first). The intervals are over references for one trained model each; the
spread over seeds is the larger noise (``docs/diagnosis/flat-go2.md``).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics

import pandas as pd

from tkoop.atomic import write_text_atomic
from tkoop.tables import frame, to_markdown, write_csv

FIELDS = ("T_sur", "E_JrPE", "E_JrAE", "E_pre(1)", "E_pre(15)")


SAME = ("suite", "eval_references", "increment_windows", "eps_fail")  # what both must share


def seeds_of(folder: pathlib.Path) -> dict[int, dict]:
    """metrics.json of each ``seed<k>/`` folder (other names, e.g. ``seed1-old``, skipped)."""
    return {int(p.parent.name[4:]): json.loads(p.read_text())
            for p in sorted(folder.glob("seed*/metrics.json")) if p.parent.name[4:].isdigit()}


def row_values(row: dict) -> dict[str, float | None]:
    """The compared figures of one row of ``metrics.json`` (``T_sur@<push>`` per protocol)."""
    plain = row["tracking"]["0.0"]
    values: dict[str, float | None] = {f"T_sur@{push}": m["T_sur"]
                                       for push, m in row["tracking"].items()}
    values.update({f"T_sur_ci@{push}": m.get("T_sur_ci") for push, m in row["tracking"].items()})
    values["E_JrPE"], values["E_JrAE"] = plain["E_JrPE"], plain["E_JrAE"]
    e_pre = row.get("E_pre") or {}
    values["E_pre(1)"], values["E_pre(15)"] = e_pre.get("1"), e_pre.get("15")
    return values


def compare(first: pathlib.Path, second: pathlib.Path) -> tuple[str, list[dict]]:
    a, b = seeds_of(first), seeds_of(second)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise SystemExit(f"no seed has metrics.json in both {first} and {second}")
    records, changes = [], {}
    for seed in seeds:
        differ = [k for k in SAME if a[seed].get(k) != b[seed].get(k)]
        if differ:
            raise SystemExit(f"seed {seed}: the two runs are not evaluated alike ({differ} "
                             f"differ): compare runs on the same suite and references")
        rows = [r for r in a[seed]["rows"] if r in b[seed]["rows"]]
        for name in rows:
            va, vb = row_values(a[seed]["rows"][name]), row_values(b[seed]["rows"][name])
            pushes = [k.split("@")[1] for k in va if k.startswith("T_sur@") and k in vb]
            for push in pushes:
                record = {"seed": seed, "row": name, "protocol": push,
                          "first": va[f"T_sur@{push}"], "first_ci": va[f"T_sur_ci@{push}"],
                          "second": vb[f"T_sur@{push}"], "second_ci": vb[f"T_sur_ci@{push}"]}
                if push == "0.0":
                    record.update({f"{k} first": va[k] for k in FIELDS[1:]})
                    record.update({f"{k} second": vb[k] for k in FIELDS[1:]})
                records.append(record)
                changes.setdefault((name, push), []).append(record["second"] - record["first"])
    lines = [f"# {second} against {first}", "",
             (f"Seeds in both: {seeds}. T_sur [95 % interval over references], first -> "
              "second; plain protocol for the other figures."), ""]
    ci = lambda c: f" [{c[0]:.1f}, {c[1]:.1f}]" if c else ""
    per_seed = [[r["seed"], r["row"], r["protocol"], f"{r['first']:.1f}{ci(r['first_ci'])}",
                 f"{r['second']:.1f}{ci(r['second_ci'])}", f"{r['second'] - r['first']:+.1f}",
                 *([_pair(r, k) for k in FIELDS[1:]] if r["protocol"] == "0.0"
                   else ["", "", "", ""])] for r in records]
    lines.append(to_markdown(frame(["seed", "row", "protocol", "T_sur first", "T_sur second",
                                    "change", "E_JrPE", "E_JrAE", "E_pre(1)", "E_pre(15)"],
                                   per_seed)))
    mean_changes = [[name, push, len(deltas), f"{statistics.mean(deltas):+.1f}",
                     ", ".join(f"{d:+.1f}" for d in deltas)]
                    for (name, push), deltas in changes.items()]
    lines += ["", "Mean change over the seeds (second minus first):", "",
              to_markdown(frame(["row", "protocol", "seeds", "mean change", "per seed"],
                                mean_changes))]
    return "\n".join(lines) + "\n", records


def _pair(record: dict, key: str) -> str:
    x, y = record[f"{key} first"], record[f"{key} second"]
    if x is None or y is None:
        return ""
    digits = 1 if key == "E_JrAE" else 4 if key == "E_JrPE" else 3
    return f"{x:.{digits}f} -> {y:.{digits}f}"


def main(argv: list[str] | None = None) -> pathlib.Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=pathlib.Path)
    parser.add_argument("second", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args(argv)
    out = args.out or args.second
    text, records = compare(args.first, args.second)
    keys = sorted({k for r in records for k in r}, key=lambda k: (k not in
                                                              ("seed", "row", "protocol"), k))
    return write_report(out / "comparison", text, records, keys)


def write_report(stem: pathlib.Path, text: str, records: list[dict],
                 keys: list[str]) -> pathlib.Path:
    """``<stem>.md`` (the markdown, also printed) and ``<stem>.csv`` (the records, ``keys``
    as columns); returns the markdown's path."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(stem.with_suffix(".md"), text)
    write_csv(pd.DataFrame([{k: r.get(k, "") for k in keys} for r in records], columns=keys),
              stem.with_suffix(".csv"))
    print(text)
    return stem.with_suffix(".md")

