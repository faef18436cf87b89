"""Reproduces one suite end to end: Tables 1-2, Figures 2-4 (Section 4), one command.

    python recipes/reproduce/reproduce.py                            # Flat-Go2, CPU scale (~1 h)
    python recipes/reproduce/reproduce.py --config-name flat-go2-small   # ~10 min
    python recipes/reproduce/reproduce.py --config-name flat-go2-paper   # the paper's counts
    python recipes/reproduce/reproduce.py seed=1 out_dir=results/flat-go2/cpu-seed1
    torchrun --standalone --nproc_per_node 4 recipes/reproduce/reproduce.py \
        --config-name flat-go2-paper train.device=cuda     # chains spread over 4 GPUs

Stages (each resumable: rerun the same command after an interruption):

1. datasets: D(0) and R-hat from the committed walking policy (``recipes/datasets``), kept
   when they exist;
2. world models, one chain each (:class:`tkoop.incremental.IncrementalLearner`, one
   wandb/CSV run per chain and seed): Algorithm 1 (``incremental``) and its two ablations
   (``no_data_increment``, ``no_dim_increment``, sharing its T(0)), each run for all
   ``algorithm.max_iterations`` increments so that they compare at equal iteration counts;
   the baselines DKRL, DKAC, DKUC, NNDM trained once on the same D(0);
3. tracking: the model each row selects (:data:`ROWS`: ``incremental`` is Algorithm 1 with
   the paper's TrackConverge applied to its chain, ``incremental_t0`` its T(0),
   ``incremental_all`` its last iteration, an ablation its last iteration), plus the
   ``replay`` and ``ppo`` reference rows, on the held-out references under the plain
   protocol and the push sweep; with ``track_increment_refs: all`` also on the increment
   references (plain), which Algorithm 1 itself tracks only where it reads them;
4. outputs in ``out_dir``: ``metrics.json``, ``table.md`` / ``table.csv`` (with 95 %
   bootstrap intervals), ``iterations.md`` / ``iterations.csv`` (every chain's every
   iteration: Table 2 at equal iteration counts), ``kstep.md`` / ``kstep.csv`` /
   ``kstep.png``, ``tracking.png``.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time
from dataclasses import asdict

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from reproduce_outputs import write_outputs
from reproduce_ranks import assign_chains, start_ranks, stop_ranks, wait_for_ranks, wait_until
from reproduce_rows import CHAINS, LABELS, ROWS, Row
from torchrl.record.loggers import get_logger

from tkoop.control.learning import ImitationConfig
from tkoop.data.dataset import write_json_atomic
from tkoop.errors import TkoopConfigError
from tkoop.incremental import IncrementalConfig, IncrementalLearner, track_converge_selection
from tkoop.methods import MethodConfig, load_model, model_payload
from tkoop.render import check_rendering, clip_of, resolve_clip_rows, write_clip
from tkoop.rl import load_checkpoint, save_checkpoint
from tkoop.rl.ppo import load_walking_policy
from tkoop.suite import ControlConfig, HeldOutEvaluation, SuiteRunner, load_suite
from tkoop.tracking import TrackingConfig, ppo_controller, replay_controller
from tkoop.training import TrainConfig, separate_models_per_rank


def load_reproduce_config(name: str, overrides: list[str] = ()) -> DictConfig:
    """The reproduction's config ``name`` (its ``defaults`` merged) with dotted overrides,
    outside hydra (for the diagnosis recipe and scripts)."""
    folder = pathlib.Path(__file__).resolve().parent / "config"
    raw = OmegaConf.load(folder / f"{name}.yaml")
    parts = [load_reproduce_config(d) for d in raw.pop("defaults", []) if d != "_self_"]
    cfg = OmegaConf.merge(*parts, raw, OmegaConf.from_dotlist(list(overrides)))
    cfg.pop("hydra", None)
    return cfg


def suite_of(cfg: DictConfig):
    """The suite (splits of D(0) and R) a reproduction config describes."""
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    return load_suite(str(data / "initial"), str(data / "references"),
                      held_out=float(cfg.held_out), eval_references=int(cfg.eval_references),
                      increment_references=cfg.increment_references,
                      increment_offsets=tuple(cfg.increment_offsets), seed=int(cfg.seed),
                      eps_fail=cfg.eps_fail)


def selected_iteration(row: Row, learner: IncrementalLearner, cfg: DictConfig) -> int:
    records = learner.records
    if row.select == "first" or len(records) == 1:
        return 0
    if row.select == "last":
        return len(records) - 1
    return track_converge_selection([r.increment_T_sur for r in records],
                                    int(cfg.algorithm.patience),
                                    float(cfg.algorithm.min_improvement))


def build_datasets(cfg: DictConfig, root: pathlib.Path) -> None:
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    if all((data / k / "metadata.json").is_file() for k in ("initial", "references")):
        return
    subprocess.run([sys.executable, str(root / "recipes/datasets/build.py"),
                    f"--config-name={cfg.datasets.config_name}", f"out_dir={data}",
                    f"policy={hydra.utils.to_absolute_path(cfg.policy)}",
                    f"hydra.run.dir={data}/hydra", *cfg.datasets.overrides], check=True)


# config keys that do not change any result: a resumed run may differ in these only
FREE_KEYS = ("rows", "reference_rows", "progress", "threads", "wandb", "out_dir", "runs_dir",
             "hydra",
             "clip", "track_increment_refs", "mpc_learning")  # mpc_learning: checked per row


def settings_changed(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ. A key the saved settings lack is an option added
    after the run was made, whose default is the old behaviour (new options are added
    that way), so it does not count; a saved key that is gone does.

    >>> settings_changed({"train": {"lr": 1e-3}}, {"train": {"lr": 1e-3, "device": "cpu"}})
    []
    >>> settings_changed({"train": {"lr": 1e-3}, "seed": 0}, {"train": {"lr": 2e-3}})
    ['seed', 'train.lr']
    """
    changed = []
    for key in sorted(saved):
        if key not in current:
            changed.append(prefix + key)
        elif isinstance(saved[key], dict) and isinstance(current[key], dict):
            changed += settings_changed(saved[key], current[key], f"{prefix}{key}.")
        elif saved[key] != current[key]:
            changed.append(prefix + key)
    return changed


def check_settings(cfg: DictConfig, runs: pathlib.Path) -> None:
    """Refuses to resume ``runs`` with settings that would change its results (a new model
    size or epoch count would otherwise silently reuse the old checkpoints); adding rows
    is allowed."""
    settings = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items()
                if k not in FREE_KEYS}
    path = runs / "settings.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        changed = settings_changed(saved, settings)
        if changed:
            raise TkoopConfigError(
                f"{runs} was made with other settings ({', '.join(changed)} differ); choose "
                f"another out_dir, or delete {runs} to start over")
    write_json_atomic(path, settings)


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
                       epoch_schedule=tuple(schedule))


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
                            patience=patience)
    runner = runner_for(cfg, suite, chain.method)
    learner = IncrementalLearner(
        runs / name, suite.initial, suite.train_ids, inc, train=runner.train,
        track=runner.track_increment_refs, evaluate=runner.evaluate,
        save_model=lambda model, summary, m=chain.method: model_payload(m, model),
        load_model=load_model, loggers=loggers_for(cfg, runs / name, name) if log else (),
        name=name,
        track_last=every or any(ROWS[r].chain == name and ROWS[r].select ==
                                "track_converge" for r in cfg.rows))
    if name != "incremental" and chain.iterate and "incremental" in learners:
        learner.bootstrap(learners["incremental"], iterations=1)
    return learner


def run_world_models(cfg: DictConfig, suite, runs: pathlib.Path, log: bool = True) -> dict:
    """Every chain the rows need, trained or resumed (``log`` false: read back only)."""
    learners = {}
    for name in chains_needed(cfg):
        learner = chain_learner(cfg, suite, runs, name, learners, log=log)
        start = time.perf_counter()
        learner.run()
        print(f"stage world models / {name}: {len(learner.records)} iteration(s) "
              f"({time.perf_counter() - start:.0f} s this call)")
        learners[name] = learner
    return learners


def train_chains_on_ranks(cfg: DictConfig, suite, runs: pathlib.Path, rank: int,
                          world: int) -> None:
    """This rank's share of the chains (``reproduce_ranks``), each trained on this rank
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
            if shares_t0(name) and rank != 0:
                # stop_at_convergence: the ablations run as many iterations as Algorithm 1
                wait_until(lambda: algorithm_1().converged if stop else
                           bool(algorithm_1().records), "Algorithm 1's T(0)")
                learners["incremental"] = algorithm_1()
            elif shares_t0(name):
                learners["incremental"] = algorithm_1()
            chain_learner(cfg, suite, runs, name, learners).run()
    wait_for_ranks()


def learned_through_mpc(cfg: DictConfig, suite, learners: dict, name: str, j: int,
                        runs: pathlib.Path) -> dict:
    """The model and MPC weights of a ``tuning`` row (cached in ``runs/mpc_learning/``):
    T(j) of its chain with the cost learned (``learned_cost``) or the model fine-tuned with
    Eq. 6 alongside (``control_aware``) through the MPC, on the increment references; and
    its evaluation (E_pre(k), held-out references plain) with those weights."""
    row = ROWS[name]
    path = runs / "mpc_learning" / f"{row.tuning}-{row.chain}-T{j}.pt"
    settings = OmegaConf.to_container(cfg.mpc_learning, resolve=True)
    if path.is_file():
        payload = load_checkpoint(path)
        if payload["settings"] != settings:
            raise TkoopConfigError(f"{path} was learned with other mpc_learning settings "
                                   f"({payload['settings']}); delete it to learn again")
        return {**payload, "model": load_model(payload["model"]),
                "control": ControlConfig(**payload["control"])}
    start = time.perf_counter()
    ml = cfg.mpc_learning
    icfg = ImitationConfig(learn_cost=row.tuning in ("learned_cost", "cost_and_model"),
                           learn_model=row.tuning in ("control_aware", "cost_and_model"),
                           learn_encoder=bool(ml.learn_encoder),
                           kstep_weight=float(ml.kstep_weight), steps=int(ml.steps),
                           batch_size=int(ml.batch_size), lr_cost=float(ml.lr_cost),
                           lr_model=float(ml.lr_model), seed=int(cfg.seed))
    learner, method = learners[row.chain], CHAINS[row.chain].method
    runner = runner_for(cfg, suite, method)
    model, control, history = runner.learn_through_mpc(
        learner.model(j), icfg, demo_stride=int(ml.demo_stride),
        initial_S=float(ml.initial_S), training_data=learner.training_data(j))
    learn_seconds = time.perf_counter() - start
    evaluation = runner.with_control(control).evaluate(model)
    payload = {"settings": settings, "model": model_payload(method, model),
               "control": asdict(control),
               "history": history, "evaluation": evaluation, "learn_seconds": learn_seconds}
    save_checkpoint(path, payload)
    print(f"stage mpc learning / {name}: imitation {history[0]['loss_imitation']:.4g} -> "
          f"{history[-1]['loss_imitation']:.4g} ({learn_seconds:.0f} s)")
    return {**payload, "model": model, "control": control}


def row_tracker(cfg: DictConfig, suite, learners: dict, name: str, j: int | None,
                runs: pathlib.Path | None = None):
    """(runner, model, controller) that track row ``name``: a chain's model T(j) (its MPC,
    with learned weights for a ``tuning`` row), or the replay / ppo controller."""
    row = ROWS[name]
    chain = CHAINS.get(row.chain)
    runner = runner_for(cfg, suite, chain.method if chain else "incremental")
    if name == "replay":
        return runner, None, replay_controller
    if name == "ppo":
        return runner, None, ppo_controller(load_walking_policy(
            hydra.utils.to_absolute_path(cfg.policy))[0])
    if row.tuning:
        tuned = learned_through_mpc(cfg, suite, learners, name, j, runs)
        return runner.with_control(tuned["control"]), tuned["model"], None
    return runner, learners[row.chain].model(j), None


def row_evaluation(cfg: DictConfig, suite, learners: dict, name: str, j: int | None,
                   runs: pathlib.Path) -> HeldOutEvaluation | None:
    """The held-out evaluation (plain) of row ``name``'s model: its chain record's, or that
    of its learned-through-the-MPC variant; None for the reference rows."""
    row = ROWS[name]
    if row.chain is None:
        return None
    if row.tuning:
        return HeldOutEvaluation.from_json(
            learned_through_mpc(cfg, suite, learners, name, j, runs)["evaluation"])
    return HeldOutEvaluation.of(learners[row.chain].records[j])


def run_tracking(cfg: DictConfig, suite, learners: dict, runs: pathlib.Path) -> dict:
    """results[row] = {"eval": {protocol: metrics}, "increment": metrics (where tracked),
    "example": ..., "chain", "iteration"}; tracking is cached per (chain, iteration), so
    rows that select the same model share it."""
    results = {}
    for name in list(cfg.rows) + list(cfg.reference_rows):
        row = ROWS[name]
        j = selected_iteration(row, learners[row.chain], cfg) if row.chain else None
        key = (f"{row.tuning}-" if row.tuning else "") + \
            (f"{row.chain}-T{j}" if row.chain else name)
        path = runs / "tracking" / f"{key}.pt"
        evaluation = row_evaluation(cfg, suite, learners, name, j, runs)
        common = {"chain": row.chain, "iteration": j,
                  "E_pre": evaluation.E_pre if evaluation else None}
        if path.is_file():
            results[name] = {**load_checkpoint(path), **common}
            continue
        start = time.perf_counter()
        runner, model, controller = row_tracker(cfg, suite, learners, name, j, runs)
        out = {"eval": {}}
        record = learners[row.chain].records[j] if row.chain and not row.tuning else None
        for push in cfg.protocols:
            if float(push) == 0.0 and evaluation:  # the chain's own evaluation
                out["eval"][str(push)] = evaluation.tracking
                out["example"] = tuple(torch.tensor(x) for x in evaluation.example)
                continue
            tracked = runner.track(model, suite.eval_refs, float(push), controller)
            out["eval"][str(push)] = tracked["metrics"]
            if float(push) == 0.0:
                out["example"] = (tracked["joint_pos"][0], tracked["ref_joint_pos"][0])
        if record and record.increment_tracking is not None:
            out["increment"] = record.increment_tracking
        elif track_increment_refs(cfg) == "all":
            out["increment"] = runner.track(model, suite.increment_refs, 0.0,
                                            controller)["metrics"]
        out["seconds"] = time.perf_counter() - start
        save_checkpoint(path, out)
        results[name] = {**out, **common}
        increment = f", increment refs {out['increment']['T_sur']:.1f}" \
            if "increment" in out else ""
        print(f"stage tracking / {name} ({key}): T_sur held-out plain "
              f"{out['eval']['0.0']['T_sur']:.1f}{increment} ({out['seconds']:.0f} s)")
    return results


def record_clip(cfg: DictConfig, suite, learners: dict, results: dict, out: pathlib.Path,
                runs: pathlib.Path) -> dict:
    """Tracks the first ``clip.references`` held-out references again with each clip row,
    plain and under the strongest push, and renders them side by side (tkoop.render).
    The plain protocol repeats the evaluation's trajectories; under pushes the kicks after
    the first differ from the evaluation's (they are drawn for fewer robots)."""
    k = int(cfg.clip.references)
    refs = suite.eval_refs[:k]
    plain = {name: r["eval"]["0.0"]["T_sur"] for name, r in results.items()}
    clips = []
    for push in sorted({0.0, max(float(p) for p in cfg.protocols)}):
        tracked = {}
        for name in resolve_clip_rows(list(cfg.clip.rows), plain):
            runner, model, controller = row_tracker(cfg, suite, learners, name,
                                                    results[name]["iteration"], runs)
            tracked[LABELS[name]] = runner.track(model, refs, push, controller)
        clips.append(clip_of(tracked, "plain" if push == 0 else f"push {push:g} m/s",
                             suite.eps_fail, k))
    loggers = loggers_for(cfg, runs / "clip", "clip") if cfg.wandb.enabled else ()
    written = write_clip(clips, out, width=int(cfg.clip.width), height=int(cfg.clip.height),
                         stride=int(cfg.clip.stride), loggers=loggers,
                         progress=bool(cfg.progress))
    for logger in loggers:  # the clip's own wandb run: closed, so its video is written
        if hasattr(getattr(logger, "experiment", None), "finish"):
            logger.experiment.finish()
    return written


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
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
    write_outputs(cfg, out, suite, learners, results, seconds)
    for stage, s in seconds.items():
        print(f"stage {stage}: {s:.0f} s (this call)")
    print(f"results: {out}/table.md, table.csv, kstep.png, tracking.png, metrics.json")
    print(json.dumps({"out_dir": str(out), **{row: r["eval"]["0.0"]["T_sur"]
                                               for row, r in results.items()}}))


if __name__ == "__main__":
    main()
