"""scripts/row_queue.sh: which calls a queue makes, in which order, and what it skips."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _queue(tmp_path: pathlib.Path, lines: list[str]) -> subprocess.CompletedProcess:
    queue = tmp_path / "queue.txt"
    queue.write_text("# a comment\n\n" + "\n".join(lines) + "\n")
    env = {**os.environ, "TKOOP_QUEUE_DRY_RUN": "1"}
    return subprocess.run(["bash", str(ROOT / "scripts/row_queue.sh"), str(queue)], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=300, check=False)


def test_the_queue_runs_only_missing_items_in_order_and_skips_locked_ones(tmp_path) -> None:
    done, partial, empty = (tmp_path / n for n in ("done", "partial", "empty"))
    for folder, rows in ((done, ["dkuc", "nndm"]), (partial, ["no_dim_increment"])):
        folder.mkdir()
        (folder / "metrics.json").write_text(json.dumps({"rows": {r: {} for r in rows}}))
    tag = tmp_path.name  # item names are unique per test run: the lock files live in runs/
    lines = [f"7 {done} dkuc,nndm", f"8 {partial} no_data_increment,no_dim_increment",
             f"9 {empty} dkrl", f"6 {empty} {tag}"]
    lock_dir = ROOT / "runs" / "queue"
    lock_dir.mkdir(parents=True, exist_ok=True)
    lock = lock_dir / f"6-{tag}.lock"
    holder = subprocess.Popen(["flock", str(lock), "sleep", "60"])
    names = ("8-no_data_increment+no_dim_increment", "9-dkrl", f"6-{tag}")
    try:
        for _ in range(100):  # until the holder has the lock
            probe = subprocess.run(["flock", "-n", str(lock), "true"], check=False)
            if probe.returncode != 0:
                break
        out = _queue(tmp_path, lines)
        call = (lock_dir / f"{names[0]}.log").read_text()
    finally:
        holder.kill()
        holder.wait()
        for name in names:
            for suffix in (".lock", ".log"):
                (lock_dir / f"{name}{suffix}").unlink(missing_ok=True)
    assert out.returncode == 0, out.stderr[-2000:]
    ran = [line.split()[2] for line in out.stdout.splitlines() if line.startswith("=== ")
           and "->" in line]
    assert ran == ["8-no_data_increment+no_dim_increment", "9-dkrl"]  # 7 done, 6 locked
    assert f"skip 6-{tag}: running elsewhere" in out.stdout
    assert f"seed=8 out_dir={partial}" in call and "rows=[no_data_increment,no_dim_increment]" \
        in call and "threads=1" in call


def test_a_missing_queue_file_is_refused(tmp_path) -> None:
    out = subprocess.run(["bash", str(ROOT / "scripts/row_queue.sh"), str(tmp_path / "none")],
                         cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2 and "no queue file" in out.stderr
