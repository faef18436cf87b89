"""The reproduction's stages (datasets, world models, tracking, outputs), run by
``reproduce.py`` once its config has passed the checks."""


from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from tkoop.errors import TkoopConfigError
from tkoop.experiment.chains import run_world_models, suite_of
from tkoop.experiment.outputs import write_outputs, write_tables
from tkoop.experiment.row_tracking import record_clip, run_tracking
from tkoop.experiment.settings import check_settings, file_lock, finished_rows
from tkoop.render import check_rendering


def build_datasets(cfg: DictConfig, root: pathlib.Path) -> None:
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    with file_lock(data):  # a call started beside this one waits, then finds them
        if all((data / k / "metadata.json").is_file() for k in ("initial", "references")):
            return
        subprocess.run([sys.executable, str(root / "recipes/datasets/build.py"),
                        f"--config-name={cfg.datasets.config_name}", f"out_dir={data}",
                        f"policy={hydra.utils.to_absolute_path(cfg.policy)}",
                        f"hydra.run.dir={data}/hydra", *cfg.datasets.overrides,
                        *([f"state_orientation={cfg.state_orientation}"]
                          if cfg.get("state_orientation") else [])], check=True)


def runs_of(cfg: DictConfig) -> pathlib.Path:
    """Models, D_incre and tracking caches (may be another run's)."""
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    return pathlib.Path(hydra.utils.to_absolute_path(cfg.runs_dir)) if cfg.get("runs_dir") \
        else out / "runs"


def reproduce(cfg: DictConfig) -> None:
    """Every stage, in order. Jobs of one seed may run at once (a hydra multirun over rows
    on the joblib or submitit launcher): the datasets are built under a lock, each chain is
    trained under its own (an ablation waits for Algorithm 1's T(0)), and each writes its
    rows' result files and remakes the tables from all of them under a third. A row whose
    result file exists is skipped (unless the clip is still to be made from it)."""
    root = pathlib.Path(__file__).resolve().parents[2]
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    runs = runs_of(cfg)
    done = finished_rows(out, cfg)  # other settings: refused now, not at the end
    clip = bool(cfg.get("clip") and cfg.clip.enabled) and not any(
        (out / f"tracking.{ext}").is_file() for ext in ("mp4", "gif"))
    if not clip and done:  # a row whose result exists is not made again
        skipped = [r for r in [*cfg.rows, *cfg.reference_rows] if r in done]
        if skipped:
            print(f"rows {skipped}: results exist in {out / 'rows'}, skipped")
        cfg = OmegaConf.merge(cfg, {"rows": [r for r in cfg.rows if r not in done],
                                    "reference_rows": [r for r in cfg.reference_rows
                                                       if r not in done]})
        if not cfg.rows and not cfg.reference_rows:
            with file_lock(out):
                write_tables(out)
            print(f"results: {out}/table.md (every row was done)")
            return
    runs.mkdir(parents=True, exist_ok=True)
    check_settings(cfg, runs)
    if clip:  # before the work, not after it
        check_rendering()
        run = list(cfg.rows) + list(cfg.reference_rows)
        missing = [r for r in cfg.clip.rows if r != "best_baseline" and r not in run]
        if missing:
            raise TkoopConfigError(f"clip rows {missing} are not among the rows run ({run}): "
                                   f"add them to rows / reference_rows, set clip.rows, or "
                                   f"clip.enabled=false")
    seconds = {}
    start = time.perf_counter()
    build_datasets(cfg, root)
    seconds["datasets"] = time.perf_counter() - start
    suite = suite_of(cfg)
    start = time.perf_counter()
    learners = run_world_models(cfg, suite, runs)
    seconds["world_models"] = time.perf_counter() - start
    start = time.perf_counter()
    results = run_tracking(cfg, suite, learners, runs)
    seconds["tracking"] = time.perf_counter() - start
    if clip:
        start = time.perf_counter()
        clip = record_clip(cfg, suite, learners, results, out, runs)
        seconds["clip"] = time.perf_counter() - start
        print(f"clip: {clip['video']} ({seconds['clip']:.0f} s, of which "
              f"{clip['render_seconds']:.0f} s rendering)")
    write_outputs(cfg, out, suite, learners, results, seconds)
    for stage, s in seconds.items():
        print(f"stage {stage}: {s:.0f} s (this call)")
    print(f"results: {out}/table.md, table.csv, kstep.png, tracking.png, metrics.json")
    print(json.dumps({"out_dir": str(out), **{row: r["eval"]["0.0"]["T_sur"]
                                               for row, r in results.items()}}))


def run(cfg: DictConfig) -> None:
    """Every stage of the reproduction ``cfg`` describes, checked beforehand by
    ``reproduce.check_inputs``."""
    torch.set_num_threads(int(cfg.threads))
    reproduce(cfg)
