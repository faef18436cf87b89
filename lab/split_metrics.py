"""One-off: the committed reproduction folders, written before one result file a job, split
into ``rows/<row>.json`` and ``chains/<chain>.json`` (tkoop.experiment.outputs), then their
tables remade from those files alone and compared with the committed ones.

    python lab/split_metrics.py results/flat-go2/cpu/seed0 ...   # or --all

Each row's file takes its entry of ``metrics.json``, its joint trajectories of
``tracking_example.json`` and the last call that made it (``calls``); each chain's file its
summary and its lines of ``iterations.csv``. Prints, per folder, whether ``table.md``,
``kstep.md``, ``iterations.md`` and the rows and chains of ``metrics.json`` came out equal,
and one JSON line last.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import subprocess

from tkoop.atomic import write_json_atomic
from tkoop.experiment.outputs import write_tables

ROOT = pathlib.Path(__file__).resolve().parents[1]
META = ("suite", "scale", "seed", "robot", "terrain", "eps_fail", "eval_references",
        "increment_windows", "settings")
COMPARED = ("table.md", "kstep.md", "iterations.md")


def _value(text: str, last: bool) -> int | float | str:
    try:
        return int(text)
    except ValueError:
        return float(text) if last and text else text


def split(folder: pathlib.Path) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    examples = json.loads((folder / "tracking_example.json").read_text())
    meta = {k: metrics[k] for k in META}
    calls = metrics.get("calls") or [{"rows": list(metrics["rows"]),
                                      "stage_seconds": metrics.get("stage_seconds", {})}]
    jobs = [{"id": f"0-{k + 1:02d}", "rows": c["rows"], "stage_seconds": c["stage_seconds"]}
            for k, c in enumerate(calls)]
    unrecorded = [r for r in metrics["rows"] if not any(r in j["rows"] for j in jobs)]
    if unrecorded:  # rows made before calls were recorded
        jobs.insert(0, {"id": "0-00", "rows": unrecorded, "stage_seconds": {}})
    for row, entry in metrics["rows"].items():
        job = [j for j in jobs if row in j["rows"]][-1]
        write_json_atomic(folder / "rows" / f"{row}.json",
                          {**meta, "job": job, "row": entry,
                           "example": examples["rows"].get(row),  # None: not kept then
                           "reference": examples["reference"]}, indent=None)
    with open(folder / "iterations.csv", newline="") as handle:
        lines = list(csv.reader(handle))[1:]
    for name, summary in metrics["chains"].items():
        mine = [[_value(v, i == len(line) - 1) for i, v in enumerate(line)]
                for line in lines if line[0] == name]
        write_json_atomic(folder / "chains" / f"{name}.json",
                          {**meta, "summary": summary, "iterations": mine})
    before = {name: (folder / name).read_text() for name in COMPARED}
    remade = write_tables(folder)
    same = {name: (folder / name).read_text() == before[name] for name in COMPARED}
    same["metrics.rows"] = remade["rows"] == metrics["rows"]
    same["metrics.chains"] = remade["chains"] == metrics["chains"]
    (folder / "tracking_example.json").unlink()
    return same


def reproduction_folders() -> list[pathlib.Path]:
    tracked = subprocess.run(["git", "ls-files", "results/*metrics.json", "lab/*metrics.json"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    return [pathlib.Path(p).parent for p in tracked
            if (ROOT / pathlib.Path(p).parent / "tracking_example.json").is_file()]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", type=pathlib.Path)
    parser.add_argument("--all", action="store_true", help="every tracked reproduction folder")
    args = parser.parse_args()
    report = {}
    for folder in (reproduction_folders() if args.all else args.folders):
        report[str(folder)] = split(folder.resolve())
        print(folder, report[str(folder)])
    print(json.dumps(report))
