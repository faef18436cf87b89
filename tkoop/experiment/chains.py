"""The reproduction's world-model chains: its config outside hydra, the suite, one
:class:`IncrementalLearner` per chain (Algorithm 1, its ablations sharing T(0), the
baselines) and the iteration each row selects."""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import hydra
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger

from tkoop.algorithms import IncrementalConfig, IncrementalLearner, track_converge_selection
from tkoop.errors import TkoopConfigError
from tkoop.experiment.configs import load_reproduce_config
from tkoop.experiment.rows import CHAINS, ROWS, Row
from tkoop.experiment.settings import file_lock, stamp_new_chain
from tkoop.methods import MethodConfig, load_model, model_payload
from tkoop.robots import get_robot_spec
from tkoop.sharded_tracking import shard_config
from tkoop.suite import ControlConfig, SuiteRunner, load_suite
from tkoop.tracking import TrackingConfig
from tkoop.training import TrainConfig


def suite_of(cfg: DictConfig):
    """The suite (splits of D(0) and R) a reproduction config describes."""
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    suite = load_suite(str(data / "initial"), str(data / "references"),
                       held_out=float(cfg.held_out), eval_references=int(cfg.eval_references),
                       increment_references=cfg.increment_references,
                       increment_offsets=tuple(cfg.increment_offsets), seed=int(cfg.seed),
                       eps_fail=cfg.eps_fail,
                       state_std_floor=float(cfg.model.state_std_floor))
    want = get_robot_spec(suite.robot).layout(cfg.get("state_orientation")).orientation
    if suite.state_orientation != want:
        raise TkoopConfigError(
            f"{data} holds states with orientation {suite.state_orientation!r}, the config "
            f"asks for {want!r} (state_orientation): point datasets.out_dir at another folder "
            f"(they are then built there), or set state_orientation to the data's")
    return suite


def finished_run_parser(doc: str, pushes: list[float], out: str) -> argparse.ArgumentParser:
    """The command line of a script that tracks a finished run's models again (see
    :func:`load_finished_run`): the run, its config and overrides, the push sizes, threads
    and the output file inside the run folder."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("run", help="a reproduction's out_dir, e.g. results/flat-go2/cpu/seed0")
    parser.add_argument("--config", default="flat-go2")
    parser.add_argument("--pushes", nargs="+", type=float, default=pushes)
    parser.add_argument("--threads", type=int, default=2, help="1 beside another heavy job")
    parser.add_argument("overrides", nargs="*",
                        help="the settings the run was made with beyond the config (key=value, "
                        "e.g. 'train.epochs=[24,19,14]'); put them before the list options")
    parser.add_argument("--out", default=out, help="file name inside the run folder")
    return parser


def load_finished_run(run: pathlib.Path, config: str, overrides: list[str] = (),
                      threads: int = 1) -> tuple[DictConfig, object, dict, pathlib.Path]:
    """(cfg, suite, learners, runs) of a reproduction already run in ``run`` (its seed read
    from ``metrics.json``), for the scripts that track its trained models again;
    ``overrides`` are the settings the run was made with beyond the config's (and narrow it:
    ``rows=[dkrl]`` loads only that chain). Refused, before any work, when the settings
    differ from the run's or a model the rows read is missing: nothing is trained here."""
    from tkoop.experiment.settings import check_settings, finished_rows

    run = pathlib.Path(run).resolve()
    if not (run / "metrics.json").is_file():
        raise TkoopConfigError(f"{run} has no metrics.json: pass a reproduction's out_dir, "
                               f"e.g. results/flat-go2/cpu/seed0")
    seed = json.loads((run / "metrics.json").read_text())["seed"]
    cfg = load_reproduce_config(config, [f"seed={seed}", f"out_dir={run}", "progress=false",
                                         f"threads={threads}", *overrides])
    runs = pathlib.Path(cfg.runs_dir).resolve() if cfg.get("runs_dir") else run / "runs"
    finished_rows(run, cfg)  # refuses results made with other settings
    check_settings(cfg, runs, write=False)  # and a runs/ made with other settings
    needed = chains_needed(cfg)
    if any(CHAINS[c].iterate for c in needed) and "incremental" not in needed:
        needed = ["incremental", *needed]  # the ablations' T(0)
    for name in needed:
        state = runs / name / "state.json"
        records = json.loads(state.read_text())["records"] if state.is_file() else []
        missing = [f"T{r['iteration']}.pt" for r in records
                   if not (runs / name / "models" / f"T{r['iteration']}.pt").is_file()]
        if not records or missing:
            raise TkoopConfigError(
                f"{runs / name} lacks trained models ({', '.join(missing) or 'state.json'}):"
                f" this tracks a finished run's models and trains none; run the reproduction "
                f"of these rows into {run} first (they are retrained there)")
    suite = suite_of(cfg)
    return cfg, suite, run_world_models(cfg, suite, runs, log=False), runs


def selected_iteration(row: Row, learner: IncrementalLearner, cfg: DictConfig) -> int:
    records = learner.records
    if row.select == "first" or len(records) == 1:
        return 0
    if row.select == "last":
        return len(records) - 1
    select_on = str(cfg.algorithm.get("select_on", "T_sur"))
    return track_converge_selection([r.score(select_on) for r in records],
                                    int(cfg.algorithm.patience),
                                    float(cfg.algorithm.min_improvement))


def loggers_for(cfg: DictConfig, run_dir: pathlib.Path, row: str) -> tuple:
    name = f"{cfg.suite}-{row}-seed{cfg.seed}"
    loggers = [get_logger("csv", logger_name=str(run_dir / "logs"), experiment_name=name)]
    if cfg.wandb.enabled:
        loggers.append(get_logger("wandb", logger_name=str(run_dir / "logs"),
                                  experiment_name=name,
                                  wandb_kwargs={"project": cfg.wandb.project,
                                                "group": cfg.suite, "mode": cfg.wandb.mode,
                                                # one run per logger, even in one process
                                                "reinit": "create_new",
                                                "config": OmegaConf.to_container(cfg)}))
    return tuple(loggers)


def runner_for(cfg: DictConfig, suite, method: str) -> SuiteRunner:
    train = OmegaConf.to_container(cfg.train, resolve=True)
    schedule = train.pop("epochs")  # J(0) or [J(0), J(1), ...] (last repeats)
    schedule = [int(e) for e in schedule] if isinstance(schedule, list) else [int(schedule)]
    return SuiteRunner(suite, method, MethodConfig(**cfg.model),
                       TrainConfig(epochs=schedule[0], **train),
                       TrackingConfig(**cfg.tracking), ControlConfig(**cfg.control),
                       ks=tuple(cfg.ks), progress=bool(cfg.progress),
                       normalization=str(cfg.get("normalization", "current")),
                       epoch_schedule=tuple(schedule),
                       shards=shard_config(OmegaConf.to_container(cfg.tracking_shards,
                                                                  resolve=True)
                                           if cfg.get("tracking_shards") else None))


def chains_needed(cfg: DictConfig) -> list[str]:
    """The chains the configured rows read, Algorithm 1's first (the ablations share its
    T(0))."""
    for row in cfg.rows:
        if row not in ROWS or ROWS[row].chain is None:
            raise TkoopConfigError(f"unknown model row {row!r}; choose from "
                                   f"{[r for r, s in ROWS.items() if s.chain]}")
    needed = {ROWS[row].chain for row in cfg.rows}
    return [c for c in CHAINS if c in needed]


def track_increment_refs(cfg: DictConfig) -> str:
    """``needed``: the increment references are tracked only where Algorithm 1 reads the
    result (D_incre, and TrackConverge on a chain a row selects from by it); ``all``: every
    row and every iteration too (the tables' "increment refs" rows; about 10 min a seed)."""
    mode = str(cfg.get("track_increment_refs", "all"))
    if mode not in ("needed", "all"):
        raise TkoopConfigError(f"track_increment_refs must be 'needed' or 'all', got {mode!r}")
    return mode


def chain_learner(cfg: DictConfig, suite, runs: pathlib.Path, name: str,
                  learners: dict, log: bool = True) -> IncrementalLearner:
    """The :class:`IncrementalLearner` of chain ``name`` in ``runs / name`` (resumes its
    state; ``learners``: the chains made before, for Algorithm 1's shared T(0); ``log``
    false: no wandb/CSV run, for a learner only read)."""
    chain = CHAINS[name]
    every = track_increment_refs(cfg) == "all"
    max_iterations = int(cfg.algorithm.max_iterations)
    stop = bool(cfg.algorithm.get("stop_at_convergence", False))
    iterations = max_iterations if chain.iterate else 0
    if stop and chain.iterate and name != "incremental" and "incremental" in learners:
        iterations = len(learners["incremental"].records) - 1  # equal iteration counts
    # stop_at_convergence false: every chain runs all its increments and TrackConverge
    # is applied when selecting; true: Algorithm 1's chain stops at TrackConverge
    patience = int(cfg.algorithm.patience) if stop and name == "incremental" \
        else max_iterations + 1
    inc = IncrementalConfig(latent_dim=int(cfg.model.latent_dim),
                            latent_increment=int(cfg.algorithm.latent_increment),
                            max_iterations=iterations,
                            data_increment=chain.data_increment,
                            dimension_increment=chain.dimension_increment,
                            min_improvement=float(cfg.algorithm.min_improvement),
                            patience=patience,
                            select_on=str(cfg.algorithm.get("select_on", "T_sur")))
    runner = runner_for(cfg, suite, chain.method)
    bootstrap = name != "incremental" and chain.iterate and "incremental" in learners
    stamp_new_chain(runs / name, learners["incremental"].dir if bootstrap else None)
    learner = IncrementalLearner(
        runs / name, suite.initial, suite.train_ids, inc, train=runner.train,
        track=runner.track_increment_refs, evaluate=runner.evaluate,
        save_model=lambda model, summary, m=chain.method: model_payload(m, model),
        load_model=load_model, loggers=loggers_for(cfg, runs / name, name) if log else (),
        name=name,
        track_last=every or any(ROWS[r].chain == name and ROWS[r].select ==
                                "track_converge" for r in cfg.rows))
    if bootstrap:
        learner.bootstrap(learners["incremental"], iterations=1)
    return learner


def run_world_models(cfg: DictConfig, suite, runs: pathlib.Path, log: bool = True) -> dict:
    """Every chain the rows need, trained or resumed (``log`` false: read back only). An
    ablation whose rows come without Algorithm 1's (a later call) still starts from
    Algorithm 1's T(0), trained alone here (later iterations come with its rows) and kept
    out of the outputs, which hold its whole chain from the earlier call."""
    learners, shared = {}, {}
    needed = chains_needed(cfg)
    if "incremental" not in needed and any(CHAINS[c].iterate for c in needed):
        start = time.perf_counter()
        with file_lock(runs / "incremental"):  # another job may be training it: its state
            source = chain_learner(cfg, suite, runs, "incremental", {}, log=False)  # read
            source.run(iterations=1)  # once that job is done
        print(f"stage world models / incremental T(0), shared by the ablations "
              f"({time.perf_counter() - start:.0f} s this call)")
        shared["incremental"] = source
    for name in needed:
        with file_lock(runs / name):  # a job beside this one trains each chain once
            learner = chain_learner(cfg, suite, runs, name, {**shared, **learners}, log=log)
            start = time.perf_counter()
            learner.run()
        print(f"stage world models / {name}: {len(learner.records)} iteration(s) "
              f"({time.perf_counter() - start:.0f} s this call)")
        learners[name] = learner
    return learners
