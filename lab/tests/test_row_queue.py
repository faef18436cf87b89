"""lab/queue/row_queue.sh: which calls a queue makes, in which order, and what it skips."""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
QUEUE_DIR = ROOT / "lab" / "queue"


def _queue(tmp_path: pathlib.Path, lines: list[str]) -> subprocess.CompletedProcess:
    queue = tmp_path / "queue.txt"
    queue.write_text("# a comment\n\n" + "\n".join(lines) + "\n")
    env = {**os.environ, "TKOOP_QUEUE_DRY_RUN": "1"}
    return subprocess.run(["bash", str(QUEUE_DIR / "row_queue.sh"), str(queue)], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=300, check=False)


def test_the_queue_runs_only_missing_items_in_order_and_skips_locked_ones(tmp_path) -> None:
    done, partial, empty = (tmp_path / n for n in ("done", "partial", "empty"))
    for folder, rows in ((done, ["dkuc", "nndm"]), (partial, ["no_dim_increment"])):
        folder.mkdir()
        (folder / "metrics.json").write_text(json.dumps({"rows": {r: {} for r in rows}}))
    tag = tmp_path.name  # item names are unique per test run: the lock files live in runs/
    lines = [f"7 {done} dkuc,nndm", f"8 {partial} no_data_increment,no_dim_increment",
             f"9 {empty} dkrl", f"6 {empty} {tag}", f"5 {empty} dkuc,replay,ppo flat-a1"]
    lock_dir = ROOT / "runs" / "queue"
    lock_dir.mkdir(parents=True, exist_ok=True)
    lock = lock_dir / f"6-{tag}.lock"
    # flock and its sleep in a session of their own, killed together below
    holder = subprocess.Popen(["flock", str(lock), "sleep", "600"], start_new_session=True)
    names = ("8-no_data_increment+no_dim_increment", "9-dkrl", f"6-{tag}",
             "flat-a1-5-dkuc+replay+ppo")
    try:
        deadline = time.monotonic() + 60  # until the holder has the lock (a loaded machine
        while time.monotonic() < deadline:  # may take a while to start it)
            probe = subprocess.run(["flock", "-n", str(lock), "true"], check=False)
            if probe.returncode != 0:
                break
            time.sleep(0.05)
        else:
            raise AssertionError("the lock holder did not take the lock within 60 s")
        out = _queue(tmp_path, lines)
        call = (lock_dir / f"{names[0]}.log").read_text()
        other_suite = (lock_dir / f"{names[3]}.log").read_text()
    finally:
        os.killpg(holder.pid, signal.SIGKILL)
        holder.wait()
        for name in names:
            for suffix in (".lock", ".log"):
                (lock_dir / f"{name}{suffix}").unlink(missing_ok=True)
    assert out.returncode == 0, out.stderr[-2000:]
    ran = [line.split()[2] for line in out.stdout.splitlines() if line.startswith("=== ")
           and "->" in line]
    # 7 done, 6 locked
    assert ran == ["8-no_data_increment+no_dim_increment", "9-dkrl", "flat-a1-5-dkuc+replay+ppo"]
    assert f"skip 6-{tag}: running elsewhere" in out.stdout
    assert f"--config-name flat-go2 seed=8 out_dir={partial}" in call
    assert "rows=[no_data_increment,no_dim_increment] reference_rows=[]" in call
    assert "threads=1" in call
    # another suite's config, and the reference rows routed to reference_rows
    assert f"--config-name flat-a1 seed=5 out_dir={empty}" in other_suite
    assert "rows=[dkuc] reference_rows=[replay,ppo]" in other_suite


def test_a_missing_queue_file_is_refused(tmp_path) -> None:
    out = subprocess.run(["bash", str(QUEUE_DIR / "row_queue.sh"), str(tmp_path / "none")],
                         cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2 and "no queue file" in out.stderr


def test_every_committed_queue_file_names_known_configs_rows_and_folders() -> None:
    """A typo in a queue file would stop a sitting's queue hours in; check each item here:
    an integer seed, a reproduction config that exists, rows the reproduction knows, and the
    out_dir that config's suite writes for that seed (``results/<suite>/cpu/seed<seed>``, or
    its ``mpc_learning/`` for the rows learned through the MPC, as ``learn.py`` writes)."""

    import yaml

    from tkoop.experiment.rows import ROWS

    configs = ROOT / "recipes" / "reproduce" / "config"
    files = sorted((QUEUE_DIR / "queues").glob("*.txt"))
    assert files, "no queue files committed"
    items = 0
    for path in files:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            where = f"{path.name}:{number}"
            seed, out_dir, rows, *rest = line.split()
            after = [c for c in rest if c.startswith("after=")]
            config = next((c for c in rest if not c.startswith("after=")), "flat-go2")
            assert len(rest) - len(after) <= 1 and len(after) <= 1, where
            assert all(re.fullmatch(r"after=[0-9a-f]{40}", c) for c in after), where
            assert seed.isdigit(), where
            assert (configs / f"{config}.yaml").exists(), where
            suite = yaml.safe_load((configs / f"{config}.yaml").read_text()).get("suite")
            assert set(rows.split(",")) <= set(ROWS), where
            seed_dir = f"results/{suite}/cpu/seed{seed}"
            if any(ROWS[r].tuning for r in rows.split(",")):  # learn.py's tables: apart
                assert out_dir == f"{seed_dir}/mpc_learning", where
                assert {ROWS[r].chain for r in rows.split(",")} == {"incremental"}, where
            else:
                assert out_dir == seed_dir, where
            items += 1
    assert items > 0


def test_an_unfinished_item_carries_its_runs_to_a_fresh_checkout_and_drops_them_when_done(
        tmp_path) -> None:
    """carry_queue.sh packs an unfinished out_dir's runs/ (refused while its item runs);
    row_queue.sh unpacks it into an out_dir without runs/ before the item, byte for byte, and
    deletes it once every item of that out_dir is done."""
    carry_dir = tmp_path / "carried"
    env = {**os.environ, "TKOOP_QUEUE_DRY_RUN": "1", "TKOOP_QUEUE_CARRY_DIR": str(carry_dir)}
    out = tmp_path / f"seed0-{tmp_path.name}"  # item names are unique per test run
    model = out / "runs" / "incremental" / "models" / "T1.partial.pt"
    model.parent.mkdir(parents=True)
    model.write_bytes(bytes(range(256)) * 40)
    # rebuilt on resume, so left out: the chains' tracking caches and D_incre, also where a
    # finished iteration used some (the ablation's second record has 120 increment rows;
    # tests/test_incremental.py checks the chain rebuilds them)
    for chain, steps in (("incremental", [0]), ("no_dim_increment", [0, 120])):
        (out / "runs" / chain / "tracking").mkdir(parents=True)
        (out / "runs" / chain / "tracking" / "T0.pt").write_bytes(b"cache")
        (out / "runs" / chain / "increments").mkdir()
        (out / "runs" / chain / "increments" / "metadata.json").write_text("{}")
        (out / "runs" / chain / "state.json").write_text(json.dumps(
            {"records": [{"increment_steps": n} for n in steps]}))
    done_model = out / "runs" / "dkuc" / "models" / "T0.pt"  # its row is in metrics.json:
    done_model.parent.mkdir(parents=True)  # no item reads the model, so it stays behind
    done_model.write_bytes(b"weights")
    (out / "runs" / "dkuc" / "state.json").write_text(json.dumps({"records": []}))
    # the rows' caches: kept for the rows still to run (ppo, the incremental chain's) and
    # for a protocol tracked before a stop; left out for the rows in metrics.json
    (out / "runs" / "tracking").mkdir()
    for cache in ("replay.pt", "ppo.pt", "dkuc-T0.pt", "incremental-T0.pt"):
        (out / "runs" / "tracking" / cache).write_bytes(b"cache")
    (out / "runs" / "tracking" / "nndm-T0.partial.pt").write_bytes(b"plain done")
    (out / "metrics.json").write_text(json.dumps({"rows": {"dkuc": {}, "replay": {}}}))
    queue = tmp_path / "queue.txt"
    tag = tmp_path.name  # as <config>: unique item names (their locks live in runs/queue)
    queue.write_text(f"0 {out} dkuc {tag}\n0 {out} incremental {tag}\n"
                     f"0 {out} replay,ppo {tag}\n")

    def script(name: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(QUEUE_DIR / name), str(queue)], cwd=ROOT,
                              env=env, capture_output=True, text=True, timeout=300,
                              check=False)

    lock_dir = ROOT / "runs" / "queue"
    lock_dir.mkdir(parents=True, exist_ok=True)
    name = f"{tag}-0-incremental"
    lock, log = lock_dir / f"{name}.lock", lock_dir / f"{name}.log"
    holder = subprocess.Popen(["flock", str(lock), "sleep", "600"], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while subprocess.run(["flock", "-n", str(lock), "true"], check=False).returncode == 0:
            assert time.monotonic() < deadline, "the lock holder did not take the lock"
            time.sleep(0.05)
        refused = script("carry_queue.sh")
    finally:
        os.killpg(holder.pid, signal.SIGKILL)
        holder.wait()
    assert refused.returncode == 3 and f"{name} is running" in refused.stderr
    assert not carry_dir.exists() or not any(carry_dir.iterdir())

    carried = script("carry_queue.sh")
    assert carried.returncode == 0, carried.stderr[-2000:]
    packed = carry_dir / f"{str(out).replace('/', '-')}.runs.tar"
    assert packed.is_file() and "1 out_dir(s) carried" in carried.stdout

    import shutil
    shutil.rmtree(out / "runs")  # a fresh checkout
    try:
        resumed = script("row_queue.sh")
        call = log.read_text()
    finally:
        for item in (name, f"{tag}-0-replay+ppo"):
            for suffix in (".lock", ".log"):
                (lock_dir / f"{item}{suffix}").unlink(missing_ok=True)
        (lock_dir / f"{packed.name}.lock").unlink(missing_ok=True)  # the restore's
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"restored {out}/runs from" in resumed.stdout
    assert model.read_bytes() == bytes(range(256)) * 40
    runs = out / "runs"
    assert not (runs / "incremental" / "tracking").exists()
    assert not (runs / "no_dim_increment" / "tracking").exists()
    assert not (runs / "incremental" / "increments").exists()
    assert not (runs / "no_dim_increment" / "increments").exists()
    assert (runs / "incremental" / "state.json").is_file()
    assert not (runs / "dkuc" / "models").exists() and (runs / "dkuc" / "state.json").is_file()
    assert sorted(p.name for p in (runs / "tracking").iterdir()) == [
        "incremental-T0.pt", "nndm-T0.partial.pt", "ppo.pt"]
    assert (runs / "tracking" / "nndm-T0.partial.pt").read_bytes() == b"plain done"
    assert f"out_dir={out}" in call and "rows=[incremental]" in call
    assert packed.is_file()  # the item still misses its row (a dry run adds none)

    (out / "metrics.json").write_text(json.dumps({"rows": {
        row: {} for row in ("dkuc", "incremental", "replay", "ppo")}}))
    done = script("row_queue.sh")
    assert done.returncode == 0, done.stderr[-2000:]
    assert not packed.exists() and "removed" in done.stdout


def _git(repo: pathlib.Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t",
                           *args], capture_output=True, text=True, check=True).stdout.strip()


def _history(repo: pathlib.Path, commits: int) -> list[str]:
    """A repository of ``commits`` commits, oldest first."""
    repo.mkdir()
    _git(repo, "init", "-q")
    shas = []
    for k in range(commits):
        (repo / "f").write_text(str(k))
        _git(repo, "add", "f")
        _git(repo, "commit", "-q", "-m", str(k))
        shas.append(_git(repo, "rev-parse", "HEAD"))
    return shas


def test_an_after_item_reruns_rows_older_than_its_commit_and_sets_their_runs_aside(
        tmp_path) -> None:
    """``after=<commit>``: a row written before <commit> (or with no recorded commit) is run
    again, its chain's models and tracking caches moved to ``runs/<chain>.before-<commit>``
    once (a resumed rerun keeps its own files); a row written at or after <commit> is done."""
    old, fix, new = _history(tmp_path / "repo", 3)
    out = tmp_path / f"seed3-{tmp_path.name}"
    runs = out / "runs"
    (runs / "dkrl" / "models").mkdir(parents=True)
    (runs / "dkrl" / "models" / "T0.pt").write_bytes(b"old model")
    (runs / "tracking").mkdir()
    for cache in ("dkrl-T0.pt", "dkrl-T0.partial.pt", "dkuc-T0.pt"):
        (runs / "tracking" / cache).write_bytes(b"cache")
    (out / "metrics.json").write_text(json.dumps({"rows": {
        "dkrl": {"commit": old}, "dkuc": {"commit": new}, "nndm": {}, "dkac": {"commit": fix}}}))
    env = {**os.environ, "TKOOP_QUEUE_DRY_RUN": "1", "TKOOP_QUEUE_REPO": str(tmp_path / "repo")}

    def rows_missing(rows: str, after: str | None) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, str(QUEUE_DIR / "queue_rows.py"), "missing", str(out), rows,
             *(["--after", after] if after else [])], env=env, capture_output=True,
            text=True, check=False)

    assert rows_missing("dkrl,dkuc,nndm,dkac", None).stdout.strip() == ""
    # old, and none recorded
    assert rows_missing("dkrl,dkuc,nndm,dkac", fix).stdout.strip() == "dkrl,nndm"
    short = rows_missing("dkuc", fix[:7])  # one commit, two spellings: two reruns; refused
    assert short.returncode != 0 and "not a full commit sha" in short.stderr
    (out / "metrics.json").write_text(json.dumps({"rows": {  # a commit this history lacks
        "dkrl": {"commit": old}, "dkuc": {"commit": "f" * 40}, "nndm": {}, "dkac": {}}}))
    unknown = rows_missing("dkuc", fix)
    assert unknown.returncode != 0 and "git cannot compare" in unknown.stderr
    queue = tmp_path / "queue.txt"
    queue.write_text(f"3 {out} dkuc {tmp_path.name} after={fix}\n")
    carry = subprocess.run(["bash", str(QUEUE_DIR / "carry_queue.sh"), str(queue)], cwd=ROOT,
                           env={**env, "TKOOP_QUEUE_CARRY_DIR": str(tmp_path / "carried")},
                           capture_output=True, text=True, timeout=300, check=False)
    assert carry.returncode == 4 and "cannot read" in carry.stderr  # not "nothing to carry"
    (out / "metrics.json").write_text(json.dumps({"rows": {
        "dkrl": {"commit": old}, "dkuc": {"commit": new}, "nndm": {}, "dkac": {"commit": fix}}}))

    tag = tmp_path.name
    queue.write_text(f"3 {out} dkrl {tag} after={fix}\n3 {out} dkuc {tag} after={fix}\n")
    lock_dir = ROOT / "runs" / "queue"
    name = f"{tag}-3-dkrl-after-{fix}"
    try:
        first = subprocess.run(["bash", str(QUEUE_DIR / "row_queue.sh"), str(queue)],
                               cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
                               check=False)
        call = (lock_dir / f"{name}.log").read_text()
        (runs / "dkrl" / "models").mkdir(parents=True, exist_ok=True)  # the rerun's first
        (runs / "dkrl" / "models" / "T0.partial.pt").write_bytes(b"the rerun's epochs")
        again = subprocess.run(["bash", str(QUEUE_DIR / "row_queue.sh"), str(queue)],
                               cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
                               check=False)
    finally:
        for suffix in (".lock", ".log"):
            (lock_dir / f"{name}{suffix}").unlink(missing_ok=True)
    assert first.returncode == 0 and again.returncode == 0, first.stderr[-2000:]
    ran = [line.split()[2] for line in first.stdout.splitlines()
           if line.startswith("=== ") and "->" in line]
    assert ran == [name]  # dkuc was written after the fix
    assert f"--config-name {tag} seed=3 out_dir={out}" in call and "rows=[dkrl]" in call
    aside = runs / f"dkrl.before-{fix}"
    assert (aside / "dkrl" / "models" / "T0.pt").read_bytes() == b"old model"
    assert sorted(p.name for p in (aside / "tracking").iterdir()) == [
        "dkrl-T0.partial.pt", "dkrl-T0.pt"]
    assert (runs / "tracking" / "dkuc-T0.pt").is_file()  # another chain's cache stays
    assert (runs / "dkrl" / f"rerun-after-{fix}").is_file()
    assert not (runs / "dkrl" / "models" / "T0.pt").exists()
    # the second sitting resumed the rerun: its files stay where they are
    assert (runs / "dkrl" / "models" / "T0.partial.pt").read_bytes() == b"the rerun's epochs"
    assert "set aside" not in again.stdout


def test_setting_algorithm_1_aside_takes_its_tuned_caches_and_refuses_lone_ablations(
        tmp_path) -> None:
    (old, fix) = _history(tmp_path / "repo", 2)
    env = {**os.environ, "TKOOP_QUEUE_REPO": str(tmp_path / "repo")}
    out, runs = tmp_path / "seed0", tmp_path / "seed0" / "runs"
    for folder, names in (("tracking", ["incremental-T2.pt", "learned_cost-incremental-T2.pt",
                                        "no_dim_increment-T1.pt", "replay.pt"]),
                          ("mpc_learning", ["learned_cost-dagger-incremental-T2.pt"]),
                          ("incremental", ["state.json"]), ("no_dim_increment", ["state.json"])):
        (runs / folder).mkdir(parents=True)
        for name in names:
            (runs / folder / name).write_text(name)
    (out / "metrics.json").write_text(json.dumps({"rows": {"incremental": {"commit": old}}}))

    def set_aside(rows: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, str(QUEUE_DIR / "queue_rows.py"),
                               "set-aside", str(out), rows, "--after", fix], env=env,
                              capture_output=True, text=True, check=False)

    lone = set_aside("incremental")  # the ablation's T(0) is Algorithm 1's old one
    assert lone.returncode != 0 and "no_dim_increment" in lone.stderr
    assert (runs / "incremental" / "state.json").is_file()  # nothing moved
    both = set_aside("incremental,no_dim_increment")
    assert both.returncode == 0, both.stderr
    aside = runs / f"incremental.before-{fix}"
    assert sorted(p.relative_to(aside).as_posix() for p in aside.rglob("*.*")) == [
        "incremental/state.json", "mpc_learning/learned_cost-dagger-incremental-T2.pt",
        "tracking/incremental-T2.pt", "tracking/learned_cost-incremental-T2.pt"]
    assert (runs / f"no_dim_increment.before-{fix}" / "tracking" /
            "no_dim_increment-T1.pt").is_file()
    assert (runs / "tracking" / "replay.pt").is_file()  # a reference row's cache stays
