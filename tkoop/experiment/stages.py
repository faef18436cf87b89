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
from omegaconf import DictConfig

from tkoop.errors import TkoopConfigError
from tkoop.experiment.chains import (
    chain_learner,
    chains_needed,
    run_world_models,
    suite_of,
)
from tkoop.experiment.outputs import write_outputs
from tkoop.experiment.ranks import (
    assign_chains,
    start_ranks,
    stop_ranks,
    wait_for_ranks,
    wait_until,
)
from tkoop.experiment.row_tracking import record_clip, run_tracking
from tkoop.experiment.rows import CHAINS
from tkoop.experiment.settings import check_settings, earlier_rows, outputs_lock
from tkoop.incremental import IncrementalLearner
from tkoop.render import check_rendering
from tkoop.training import separate_models_per_rank


def build_datasets(cfg: DictConfig, root: pathlib.Path) -> None:
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    with outputs_lock(data):  # a call started beside this one waits, then finds them
        if all((data / k / "metadata.json").is_file() for k in ("initial", "references")):
            return
        subprocess.run([sys.executable, str(root / "recipes/datasets/build.py"),
                        f"--config-name={cfg.datasets.config_name}", f"out_dir={data}",
                        f"policy={hydra.utils.to_absolute_path(cfg.policy)}",
                        f"hydra.run.dir={data}/hydra", *cfg.datasets.overrides,
                        *([f"state_orientation={cfg.state_orientation}"]
                          if cfg.get("state_orientation") else [])], check=True)


def train_chains_on_ranks(cfg: DictConfig, suite, runs: pathlib.Path, rank: int,
                          world: int) -> None:
    """This rank's share of the chains (:mod:`tkoop.experiment.ranks`), each trained on this rank
    alone; returns when every rank is done."""
    chains = chains_needed(cfg)
    iterations = int(cfg.algorithm.max_iterations)
    stop = bool(cfg.algorithm.get("stop_at_convergence", False))

    def shares_t0(name: str) -> bool:  # bootstraps from Algorithm 1's chain
        return CHAINS[name].iterate and name != "incremental" and "incremental" in chains

    def cost(name: str) -> int:  # models the chain trains
        return iterations + 1 - shares_t0(name) if CHAINS[name].iterate else 1

    def algorithm_1() -> IncrementalLearner:
        return chain_learner(cfg, suite, runs, "incremental", {}, log=False)

    mine = assign_chains(chains, world, cost, shares_t0)[rank]
    print(f"rank {rank}/{world}: chains {mine}")
    with separate_models_per_rank():
        for name in mine:
            learners = {}
            if shares_t0(name):
                if rank != 0:  # rank 0 has just trained it; stop_at_convergence: the
                    # ablations run as many iterations as Algorithm 1, so wait for all
                    wait_until(lambda: algorithm_1().converged if stop else
                               bool(algorithm_1().records), "Algorithm 1's T(0)")
                learners["incremental"] = algorithm_1()
            chain_learner(cfg, suite, runs, name, learners).run()
    wait_for_ranks()


def runs_of(cfg: DictConfig) -> pathlib.Path:
    """Models, D_incre and tracking caches (may be another run's)."""
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    return pathlib.Path(hydra.utils.to_absolute_path(cfg.runs_dir)) if cfg.get("runs_dir") \
        else out / "runs"


def reproduce(cfg: DictConfig, world: int = 1) -> None:
    """Every stage (rank 0 under ``torchrun``, which trains its share of the chains, waits
    for the other ranks' and goes on alone)."""
    root = pathlib.Path(__file__).resolve().parents[2]
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    runs = runs_of(cfg)
    earlier_rows(out, runs, cfg)  # rows made with other settings: refused now, not at the end
    runs.mkdir(parents=True, exist_ok=True)
    check_settings(cfg, runs)
    if cfg.get("clip") and cfg.clip.enabled:  # before the work, not after it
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
    if world > 1:
        wait_for_ranks()  # the datasets are there
        train_chains_on_ranks(cfg, suite, runs, 0, world)
        stop_ranks()  # rank 0 goes on as one process (its later stages never train DDP)
    learners = run_world_models(cfg, suite, runs, log=world == 1)  # torchrun: read back
    seconds["world_models"] = time.perf_counter() - start
    start = time.perf_counter()
    results = run_tracking(cfg, suite, learners, runs)
    seconds["tracking"] = time.perf_counter() - start
    if cfg.get("clip") and cfg.clip.enabled:
        start = time.perf_counter()
        clip = record_clip(cfg, suite, learners, results, out, runs)
        seconds["clip"] = time.perf_counter() - start
        print(f"clip: {clip['video']} ({seconds['clip']:.0f} s, of which "
              f"{clip['render_seconds']:.0f} s rendering)")
    with outputs_lock(out):  # another call may be writing rows of the same seed
        write_outputs(cfg, out, suite, learners, results, seconds,
                      earlier_rows(out, runs, cfg))
    for stage, s in seconds.items():
        print(f"stage {stage}: {s:.0f} s (this call)")
    print(f"results: {out}/table.md, table.csv, kstep.png, tracking.png, metrics.json")
    print(json.dumps({"out_dir": str(out), **{row: r["eval"]["0.0"]["T_sur"]
                                               for row, r in results.items()}}))


def run(cfg: DictConfig) -> None:
    """Every stage of the reproduction ``cfg`` describes, checked beforehand by
    ``reproduce.check_inputs`` (on ``torchrun``, rank 0 runs them and the others train
    their share of the chains)."""
    torch.set_num_threads(int(cfg.threads))
    rank, world = start_ranks(str(cfg.train.get("device", "cpu")))  # torchrun: several
    try:
        if rank == 0:
            reproduce(cfg, world)
        else:
            wait_for_ranks()  # the datasets
            train_chains_on_ranks(cfg, suite_of(cfg), runs_of(cfg), rank, world)
    finally:
        stop_ranks()
