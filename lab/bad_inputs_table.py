"""Runs every bad input of tests/test_bad_inputs.py as a user would, times each refusal and
writes docs/bad-inputs.md (one row per input: the recipe, what was typed, the first line of
the error as printed, the seconds to refusal, whether the call wrote nothing).

    python lab/bad_inputs_table.py            # about a minute; rewrites docs/bad-inputs.md

The cases, their fixed arguments and the set-ups (a finished run of other settings, a junk
policy file, dataset metadata) are the test module's own, so the table and the tests cannot
drift apart. Times are wall-clock seconds of one call each, on whatever machine runs this.
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import test_bad_inputs as cases  # noqa: E402

EXCEPTION = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Exit)\b[^:]*: ")


def error_line(stderr: str) -> str:
    """The first line of the error as printed: the raised exception's line of a traceback,
    argparse's ``error:`` line, or hydra's own message (its first line)."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    raised = [line for line in lines if EXCEPTION.match(line)]
    if raised:
        return raised[-1]
    usage = [line for line in lines if ": error: " in line]
    if usage:
        return usage[-1]
    return next((line for line in lines if not line.startswith("Error executing job")), "")


def timed(run) -> tuple[subprocess.CompletedProcess, float]:
    start = time.perf_counter()
    result = run()
    return result, time.perf_counter() - start


def subprocess_rows() -> list[dict]:
    rows = []

    def record(recipe, typed, named, run, out_dirs):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = pathlib.Path(tmp)
            result, seconds = timed(lambda: run(tmp))
            line = error_line(result.stderr).replace(f"{tmp}/fake", "<fake>")
            line = line.replace(str(tmp), "<tmp>").replace(f"{ROOT}/", "")
            rows.append({"recipe": recipe, "typed": typed, "line": line,
                         "seconds": seconds, "refused": result.returncode != 0,
                         "named": named in result.stderr,
                         "clean": not any((tmp / d).exists() for d in out_dirs)})
        print(f"{seconds:5.1f} s  {recipe} {typed}: {line[:100]}", flush=True)

    for args, named in cases.REPRODUCE_CASES:
        record("reproduce/reproduce.py", " ".join(args), named,
               lambda tmp, a=args: cases._reproduce(tmp, *a), ("data", "out"))

    def other_settings(tmp):
        cases.finished_run(tmp)
        before = cases._tree_hashes(tmp / "out")
        result = cases._reproduce(tmp)
        assert cases._tree_hashes(tmp / "out") == before, "the finished run was changed"
        return result

    record("reproduce/reproduce.py", "(out_dir holds a finished run made with seed=99)",
           "other settings (seed", other_settings, ("data",))
    record("reproduce/reproduce.py", "policy=<tmp>/policy.pt (a file of junk bytes)",
           "policy.pt", lambda tmp: cases._reproduce(tmp, f"policy={cases.corrupt_policy(tmp)}"),
           ("data", "out"))
    for args, named in cases.DATASETS_CASES:
        record("datasets/build.py", " ".join(args), named,
               lambda tmp, a=args: cases._datasets(tmp, *a), ("data",))
    for recipe, args, named in cases.RECIPE_CASES:
        typed = " ".join(args).replace("{fake}", "<fake>")
        record(recipe, typed, named, lambda tmp, r=recipe, a=args: cases._recipe(r, tmp, *a),
               ("out",))
    return rows


def library_rows() -> list[dict]:
    """The two dataset checks of the test module, in process (no recipe: the reader)."""
    from tkoop.data import TrajectoryDataset
    from tkoop.data.dataset import _chunk_sha256

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        dataset = cases._dataset(tmp / "nan", torch.randn(3, 5, 35))
        dataset.rows.get("state")[4, 0] = float("nan")
        meta_file = tmp / "nan" / "metadata.json"
        meta = json.loads(meta_file.read_text())
        for chunk in meta["chunks"]:
            chunk["sha256"] = _chunk_sha256(dataset.rows[chunk["start"]:chunk["stop"]])
        meta_file.write_text(json.dumps(meta))
        cases._dataset(tmp / "cut", torch.randn(2, 4, 35))
        storage = tmp / "cut" / "storage" / "state.memmap"
        storage.write_bytes(storage.read_bytes()[:100])
        for typed, folder in (("a dataset with NaN states under valid hashes", "nan"),
                              ("a dataset whose state.memmap is truncated", "cut")):
            start = time.perf_counter()
            try:
                TrajectoryDataset.load(tmp / folder)
                line = "(loaded: not refused)"
            except Exception as error:  # the row shows whatever was raised
                line = f"{type(error).__module__}.{type(error).__name__}: " \
                       f"{str(error).splitlines()[0]}"
            rows.append({"recipe": "TrajectoryDataset.load (library)", "typed": typed,
                         "line": line.replace(str(tmp), "<tmp>"),
                         "seconds": time.perf_counter() - start})
    return rows


def cell(text: str) -> str:
    return "`" + text.replace("|", "\\|").replace("`", "'") + "`"


def write(rows: list[dict], library: list[dict], started: tuple, ended: tuple) -> None:
    shown = lambda arg: arg.replace("{tmp}", "<tmp>").replace("{fake}", "<fake>")
    fixed = "; ".join(f"`{recipe}`: " + (" ".join(f"`{shown(a)}`" for a in args) or "(none)")
                      for recipe, args in cases.RECIPES.items())
    md = [
        "# Bad inputs: what is refused before any work",
        "",
        "Every recipe checks its inputs before it imports torch, TorchRL or MuJoCo, builds a "
        "dataset, trains a model or makes a folder. Checked first: the config against its "
        "typed schema (`tkoop.experiment.configs`, `tkoop.experiment.recipe_configs`: "
        "unknown keys, types, choices of every string option the code switches on, ranges "
        "of counts, shares and learning rates, cross-field rules such as a minibatch count "
        "above the batch or a clip row that is not run); then the settings of an existing "
        "run (a reproduction's `out_dir` / `runs_dir`, a theorem sweep's `points.json` made "
        "with other settings or data); then the input files it needs (walking policy, "
        "datasets and their metadata, e.g. references too short for `tracking.steps`, "
        "model files, a chain's state, the reproduction config a diagnosis names); then "
        "each checkpoint it will read, opened with `weights_only=True` "
        "(`tkoop.rl.checkpoint.load_checkpoint`), so a corrupt, truncated or unsafe file "
        "stops the call too. A refused call exits non-zero with a `TkoopConfigError` (or "
        "hydra's / argparse's own error) naming the key or file, and guarantees that "
        "nothing was written or changed: no output or run folder is made and an existing "
        "run is left byte for byte as it was. (Hydra itself makes its `hydra.run.dir` and "
        "job log before a recipe starts; point it elsewhere with `hydra.run.dir=...`.)",
        "",
        "What each recipe checks beyond its schema, in this order:",
        "",
        "- `reproduce/reproduce.py`: an `out_dir` / `runs_dir` made with other settings; "
        "the walking `policy` (read) where the datasets are still to be built or the `ppo` "
        "row runs it.",
        "- `datasets/build.py`: the schema only (the policy is read next, before any "
        "robot is simulated).",
        "- `ppo/train.py`: `checkpoint.resume_from` (read; it must hold a training state) "
        "where the run folder has no `last.pt` yet, `init_from` (read; it must hold a "
        "policy) where the run does not resume; minibatches against the batch, "
        "`total_frames` against one batch, `lr` within `[lr_min, lr_max]`, gait reward "
        "terms against `env.gait`.",
        "- `ppo/evaluate.py` (argparse): the flags against `EvaluateArgs`, named as typed "
        "(`--num-envs`); `--checkpoint` exists (read next by `load_walking_policy`).",
        "- `koopman/train.py`: the `dataset` (its `metadata.json`).",
        "- `tracking/track.py`: the `references` (their metadata: enough states for "
        "`tracking.start_index` + `tracking.steps`), `models/<method>.pt` for every method "
        "and the `policy` of the `ppo` row (all read); `protocols` holds 0.0; `clip.rows` "
        "are among the rows run.",
        "- `tracking/render.py`: `run` given, and its `clip_states.pt` exists.",
        "- `diagnose/diagnose.py`: the named `reproduce_config`; that config with "
        "`reproduce_overrides`, and with each row's `overrides`, against the "
        "reproduction's schema; its datasets; for every row still to compute, its model "
        "file (read), its chain's state holding the iteration to retrain, or the policy of "
        "a `controller: ppo` row (read).",
        "- `theorem/theorem.py`: the `dataset` (its metadata: `ms` / `fixed_m` within its "
        "transitions); an `out_dir/points.json` measured with other settings or data; `ks` "
        "holds 1 and 15 (each point reports both).",
        "",
        "Each row below is a case of `tests/test_bad_inputs.py`, run by "
        "`python lab/bad_inputs_table.py` as a separate process as a user would type it; "
        "\"first line\" is the first line of the error as printed (the exception line of "
        "the traceback, argparse's `error:` line, or hydra's message), \"s\" the "
        "wall-clock seconds from start to refusal, \"nothing written\" that no output "
        "folder appeared. Measured on "
        f"{datetime.date.today().isoformat()} on a {os.cpu_count()}-core machine under "
        f"load (other experiments running; 1-min load average {started[0]:.1f} at the start "
        f"and {ended[0]:.1f} at the end); an idle machine refuses faster. A refusal that "
        "reads a checkpoint (the junk policy) pays for importing torch; every other one "
        "comes before it (for the PPO, world-model, tracking, rendering, diagnosis and "
        "theorem cases the test asserts it with `python -X importtime`).",
        "",
        f"Arguments every call also gets: `reproduce/reproduce.py`: `--config-name "
        f"flat-go2-small` (unless given) `out_dir=<tmp>/out` `datasets.out_dir=<tmp>/data` "
        f"`hydra.run.dir=<tmp>/hydra` `threads=1`; `datasets/build.py`: `out_dir=<tmp>/data` "
        f"`hydra.run.dir=<tmp>/h`; {fixed}. `<tmp>` is a fresh folder per call, `<fake>` a "
        f"folder of dataset metadata alone (D(0): 24 trajectories of 101 states, R: 4 of "
        f"241).",
        "",
        "| recipe | input as typed | first line of the error | s | nothing written |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        ok = "yes" if row["clean"] else "NO"
        flag = "" if row["refused"] and row["named"] else " (NOT as the test expects)"
        md.append(f"| {row['recipe']} | {cell(row['typed'])} | {cell(row['line'])}{flag} | "
                  f"{row['seconds']:.1f} | {ok} |")
    md += ["", "The dataset reader's own checks (the same test module, in process; no recipe):",
           "", "| reader | input | first line of the error | s |", "|---|---|---|---|"]
    for row in library:
        md.append(f"| {row['recipe']} | {row['typed']} | {cell(row['line'])} | "
                  f"{row['seconds']:.3f} |")
    (ROOT / "docs" / "bad-inputs.md").write_text("\n".join(md) + "\n")


def main() -> None:
    started = os.getloadavg()
    rows = subprocess_rows()
    library = library_rows()
    write(rows, library, started, os.getloadavg())
    bad = [r for r in rows if not (r["refused"] and r["named"] and r["clean"])]
    print(f"{len(rows)} calls, {len(library)} reader checks; docs/bad-inputs.md written"
          + (f"; {len(bad)} not as expected" if bad else ""))


if __name__ == "__main__":
    main()
