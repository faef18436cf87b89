"""A seed's cost per row and stage in core-seconds, from the reproduction's own records, and
the ratio against another run of the same suite (the former code, another machine):

    python benchmarks/seed_cost.py results/flat-go2/cpu/seed0
    python benchmarks/seed_cost.py results/flat-go2/cpu/seed0 --against <former run folder>

Read from a run folder (``recipes/reproduce/reproduce.py``'s ``out_dir``):

- ``chains/<chain>.json``: each iteration's seconds (``iterations``' last column: T(j)'s
  training, and its tracking of the increment references for D_incre and TrackConverge);
  a chain is shared by the rows that read it (``incremental``, ``incremental_t0`` and
  ``incremental_all`` read one), and a T(0) shared by chains (the ablations start from
  Ours' T(0)) is counted once in the stage total;
- ``rows/<row>.json``: the row's evaluation tracking seconds (every protocol) and its call's
  ``stage_seconds`` (datasets, world_models, tracking) and ``threads``; rows that track
  the same model share one cached tracking (``Row.tracking_key``), counted once.

Core-seconds are wall seconds times the call's torch threads (recorded since the field
exists; older calls count as one thread, the CPU scale's setting: ``threads_recorded``
says which). ``chains`` in the stages is Algorithm 1 and the baselines' iterations;
``world_models_other`` what a call's world_models stage held beyond its chains' iterations
(loading models, copying a shared T(0)). The datasets are counted once (the call that
collected them). Calls recorded before stage seconds existed give only their chains and
rows (``complete: false``). Prints JSON last.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from tkoop.experiment.rows import ROWS


def read_run(run: pathlib.Path) -> dict:
    """The records of one run folder: {"chains": {name: seconds}, "rows": {row: seconds},
    "calls": {id: {"rows", "stage_seconds", "threads"}}}."""
    if not (run / "rows").is_dir():
        raise SystemExit(f"{run} holds no rows/: give a reproduction's out_dir "
                         f"(e.g. results/flat-go2/cpu/seed0)")
    chains = {p.stem: [(_training_key(p.stem, line), float(line[-1]))
                       for line in json.loads(p.read_text())["iterations"]]
              for p in sorted((run / "chains").glob("*.json"))}
    rows, calls = {}, {}
    for p in sorted((run / "rows").glob("*.json")):
        record = json.loads(p.read_text())
        row = record["row"]
        rows[p.stem] = {"seconds": float(row["tracking_seconds"]), "chain": row.get("chain"),
                        "call": record["job"]["id"],
                        "tracking": ROWS[p.stem].tracking_key(p.stem,
                                                              row.get("selected_iteration"))}
        calls[record["job"]["id"]] = record["job"]
    return {"chains": chains, "rows": rows, "calls": calls}


def _training_key(chain: str, line: list) -> tuple:
    """Which training an iteration's line records: a T(0) shared by chains is copied with
    its record, so its line equals the source's in every column but the chain's name
    (n(0), |D(0)|, loss, T_sur, E_pre, seconds): one training, counted once."""
    return ("T0", *line[1:]) if line[1] == 0 else (chain, line[1])


def seed_cost(run: pathlib.Path) -> dict:
    """Core-seconds per chain, row and stage of the run in ``run`` (the module doc)."""
    records = read_run(run)
    threads = {cid: int(call.get("threads", 1)) for cid, call in records["calls"].items()}
    chain_threads = {}
    for r in records["rows"].values():
        if r["chain"]:
            chain_threads.setdefault(r["chain"], threads[r["call"]])
    trainings: dict[tuple, float] = {}
    for c, lines in records["chains"].items():
        for key, seconds in lines:  # a shared T(0): the most threads of the calls reading it
            trainings[key] = max(trainings.get(key, 0.0), seconds * chain_threads.get(c, 1))
    chains = {c: sum(trainings[key] for key, _ in lines) for c, lines in records["chains"].items()}
    rows = {row: r["seconds"] * threads[r["call"]] for row, r in records["rows"].items()}
    trackings = {r["tracking"]: rows[row] for row, r in records["rows"].items()}  # shared once
    stages = {"datasets": 0.0, "chains": sum(trainings.values()),
              "world_models_other": 0.0, "evaluation_tracking": sum(trackings.values())}
    complete = True
    for cid, call in records["calls"].items():
        seen = call.get("stage_seconds") or {}
        if not seen:
            complete = False
            continue
        trained = {records["rows"][row]["chain"] for row in call["rows"]
                   if records["rows"].get(row, {}).get("chain")}
        stages["datasets"] = max(stages["datasets"], seen.get("datasets", 0.0) * threads[cid])
        in_call = {key for c in trained for key, _ in records["chains"].get(c, [])}
        stages["world_models_other"] += max(  # 0 where the call reused trained models
            0.0, seen.get("world_models", 0.0) * threads[cid]
            - sum(trainings[key] for key in in_call))
    total = sum(stages.values())
    return {"run": str(run), "chains_core_s": chains, "rows_core_s": rows,
            "stages_core_s": stages, "total_core_s": total, "total_core_hours": total / 3600,
            "complete": complete,
            "threads_recorded": all("threads" in c for c in records["calls"].values())}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=pathlib.Path, help="a reproduction's out_dir")
    parser.add_argument("--against", type=pathlib.Path, default=None,
                        help="another run folder of the same suite: ratios run / against")
    args = parser.parse_args(argv)
    result = {"benchmark": "seed_cost", **seed_cost(args.run)}
    if args.against is not None:
        other = seed_cost(args.against)
        result["against"] = other
        result["ratio_total"] = result["total_core_s"] / other["total_core_s"]
        result["ratio_stages"] = {k: v / other["stages_core_s"][k]
                                  for k, v in result["stages_core_s"].items()
                                  if other["stages_core_s"].get(k)}
        result["ratio_rows"] = {k: v / other["rows_core_s"][k]
                                for k, v in result["rows_core_s"].items()
                                if other["rows_core_s"].get(k)}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
