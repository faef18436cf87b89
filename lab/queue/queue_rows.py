"""Which rows of a row-queue item (lab/queue/row_queue.sh) are still to run, and, for an item
that reruns rows made before a code change (``after=<commit>``), setting the stale runs aside.

    python lab/queue/queue_rows.py missing OUT_DIR ROWS [--after COMMIT]
    python lab/queue/queue_rows.py set-aside OUT_DIR ROWS --after COMMIT

``missing`` prints the comma-separated rows of ROWS not yet in ``OUT_DIR/metrics.json``;
with ``--after``, a row also counts as missing when it was written by code older than
COMMIT: its entry has no ``commit`` (rows written before reproductions recorded one) or
COMMIT is not an ancestor of it (``git merge-base --is-ancestor``).

``set-aside`` prepares such a rerun: each stale row's chain (``runs/<chain>/``, its models
and records, and the caches made from them: ``runs/tracking/<chain>-T<j>*.pt`` and the
tuning rows' ``<key>-<chain>-T<j>*.pt`` there and in ``runs/mpc_learning/``) moves to
``runs/<chain>.before-<COMMIT>/``, so that the reproduction trains the chain again instead
of resuming the old models; ``runs/<chain>/rerun-after-<COMMIT>`` marks the new run, so a
call stopped midway and resumed in a later sitting keeps its own epochs. Reference rows
(replay, ppo) have no chain: their tracking caches ``runs/tracking/<row>*.pt`` move.
COMMIT is a full sha (it names folders, markers and the queue's locks). Assumes the
reproduction's default ``runs_dir`` (``<out_dir>/runs``).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import shutil
import subprocess

from tkoop.experiment.rows import ROWS

ROOT = pathlib.Path(__file__).resolve().parents[2]

# the repository whose history orders the commits (another one in the tests)
REPO = pathlib.Path(os.environ.get("TKOOP_QUEUE_REPO", ROOT))


def is_ancestor(older: str, newer: str) -> bool:
    """Whether commit ``older`` is ``newer`` or one of its ancestors (in :data:`REPO`)."""
    out = subprocess.run(["git", "-C", str(REPO), "merge-base", "--is-ancestor", older, newer],
                         capture_output=True, text=True, check=False)
    if out.returncode > 1:  # 1: not an ancestor; 128: an unknown commit
        raise SystemExit(f"queue_rows.py: git cannot compare {older} with {newer}: "
                         f"{out.stderr.strip()} (fetch the full history, or fix after=)")
    return out.returncode == 0


def check_commit(after: str) -> str:
    """``after`` must be a full sha: it names the set-aside folders, markers and locks, so
    two spellings of one commit would be two reruns."""
    if not re.fullmatch(r"[0-9a-f]{40}", after):
        raise SystemExit(f"queue_rows.py: after={after} is not a full commit sha; write "
                         f"after=$(git rev-parse {after}) in the queue file")
    return after


def missing(out_dir: pathlib.Path, rows: list[str], after: str | None) -> list[str]:
    if after:
        check_commit(after)
    path = out_dir / "metrics.json"
    have = json.loads(path.read_text())["rows"] if path.exists() else {}
    stale = [r for r in rows if r not in have]
    if after:
        stale += [r for r in rows if r in have and not (
            have[r].get("commit") and is_ancestor(after, have[r]["commit"]))]
    return [r for r in rows if r in stale]


def set_aside(out_dir: pathlib.Path, rows: list[str], after: str) -> list[str]:
    """Moves the stale rows' runs (above) aside; returns what moved."""
    tuned = [r for r in rows if ROWS[r].tuning]
    if tuned:  # their caches (runs/mpc_learning/) hang off a chain's model: not handled here
        raise SystemExit(f"queue_rows.py: rows learned through the MPC ({tuned}) cannot be "
                         f"rerun with after=; delete their runs/mpc_learning/ caches by hand")
    runs, moved = out_dir / "runs", []
    stale = missing(out_dir, rows, after)
    chains = {ROWS[r].chain for r in stale} - {None}
    bootstrapped = {c for c in ("no_data_increment", "no_dim_increment")
                    if (runs / c).exists() and c not in chains}
    if "incremental" in chains and bootstrapped:
        raise SystemExit(f"queue_rows.py: the ablations {sorted(bootstrapped)} start from "
                         f"Algorithm 1's T(0): rerun their rows in the same item as Algorithm "
                         f"1's, or set their runs/ aside by hand")
    for r in stale:
        chain = ROWS[r].chain
        name = chain or r
        marker = runs / name / f"rerun-after-{after}"
        if marker.exists():  # this rerun's own run (or its chain's, set aside for a row
            continue  # listed before), resumed
        aside = runs / f"{name}.before-{after}"
        # tracking caches: <chain>-T<j>.pt, the tuning rows' <key>-<chain>-T<j>.pt (also in
        # mpc_learning/, with the learned weights); a reference row's <row>.pt
        caches = sorted(p for folder in ("tracking", "mpc_learning") for pattern in (
            (f"{chain}-T*.pt", f"*-{chain}-T*.pt") if chain else (f"{r}.pt", f"{r}.*.pt"))
            for p in (runs / folder).glob(pattern))
        if (runs / name).exists() or caches:
            if aside.exists():
                raise SystemExit(f"queue_rows.py: {aside} exists but {marker} does not: move "
                                 f"or delete one of them by hand, then run the queue again")
            aside.mkdir(parents=True)
            if (runs / name).exists():
                shutil.move(str(runs / name), str(aside / name))
            for cache in caches:
                (aside / cache.parent.name).mkdir(exist_ok=True)
                shutil.move(str(cache), str(aside / cache.parent.name / cache.name))
            moved.append(str(aside))
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    return moved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("missing", "set-aside"))
    parser.add_argument("out_dir", type=pathlib.Path)
    parser.add_argument("rows", help="comma-separated rows of the queue item")
    parser.add_argument("--after", default=None, help="rerun rows written before this commit")
    args = parser.parse_args()
    rows = args.rows.split(",")
    if args.action == "missing":
        print(",".join(missing(args.out_dir, rows, args.after)))
    else:
        unknown = [r for r in rows if r not in ROWS]
        if unknown:
            raise SystemExit(f"queue_rows.py: unknown rows {unknown}; known: {sorted(ROWS)}")
        if not args.after:
            raise SystemExit("queue_rows.py set-aside needs --after COMMIT")
        for path in set_aside(args.out_dir, rows, args.after):
            print(f"set aside the runs made before {args.after}: {path}")


if __name__ == "__main__":
    main()
