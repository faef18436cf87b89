"""The reproduction's tracking stage: each row's model (or the replay / ppo controller, or
a model learned through the MPC) on the held-out references under every protocol, cached
per (chain, iteration); and the clip of the first references."""

from __future__ import annotations

import pathlib
import time
from dataclasses import asdict

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from tkoop.control.learning import ImitationConfig
from tkoop.errors import TkoopConfigError
from tkoop.experiment.chains import (
    loggers_for,
    runner_for,
    selected_iteration,
    track_increment_refs,
)
from tkoop.experiment.rows import CHAINS, LABELS, ROWS
from tkoop.experiment.settings import CODE_VERSION, UNKNOWN_CODE, chain_code
from tkoop.methods import load_model, model_payload
from tkoop.render import clip_of, resolve_clip_rows, write_clip
from tkoop.rl import load_checkpoint, save_checkpoint
from tkoop.rl.checkpoint import fault_point
from tkoop.suite import ControlConfig, HeldOutEvaluation
from tkoop.tracking import ppo_controller, replay_controller


def learned_through_mpc(cfg: DictConfig, suite, learners: dict, name: str, j: int,
                        runs: pathlib.Path) -> dict:
    """The model and MPC weights of a ``tuning`` row (cached in ``runs/mpc_learning/``):
    T(j) of its chain with the cost learned (``learned_cost``) or the model fine-tuned with
    Eq. 6 alongside (``control_aware``) through the MPC, on the increment references; and
    its evaluation (E_pre(k), held-out references plain) with those weights. A learned-cost
    record stores no model (``"model": None``: the row tracks T(j) itself); its settings,
    weights, history and evaluation are kept as for the other modes."""
    row = ROWS[name]
    path = runs / "mpc_learning" / f"{row.tuning_key}-{row.chain}-T{j}.pt"
    learns_model = row.tuning in ("control_aware", "cost_and_model")
    settings = OmegaConf.to_container(cfg.mpc_learning, resolve=True)
    dagger = row.demos == "visited"
    if not dagger:  # DAgger's own settings do not touch the other rows' caches
        settings = {k: v for k, v in settings.items() if not k.startswith("dagger")}
    if path.is_file():
        payload = load_checkpoint(path)
        if payload["settings"] != settings:
            raise TkoopConfigError(f"{path} was learned with other mpc_learning settings "
                                   f"({payload['settings']}); delete it to learn again")
        model = learners[row.chain].model(j) if payload["model"] is None \
            else load_model(payload["model"])  # records before 2026-12-22 always hold one
        return {**payload, "model": model, "control": ControlConfig(**payload["control"])}
    start = time.perf_counter()
    ml = cfg.mpc_learning
    icfg = ImitationConfig(learn_cost=row.tuning in ("learned_cost", "cost_and_model"),
                           learn_model=learns_model,
                           learn_encoder=bool(ml.learn_encoder),
                           kstep_weight=float(ml.kstep_weight), steps=int(ml.steps),
                           batch_size=int(ml.batch_size), lr_cost=float(ml.lr_cost),
                           lr_model=float(ml.lr_model), seed=int(cfg.seed))
    learner, method = learners[row.chain], CHAINS[row.chain].method
    runner = runner_for(cfg, suite, method)
    expert = ppo_controller.from_checkpoint(hydra.utils.to_absolute_path(cfg.policy)) \
        if dagger else None
    model, control, history = runner.learn_through_mpc(
        learner.model(j), icfg, demo_stride=int(ml.demo_stride),
        initial_S=float(ml.initial_S), training_data=learner.training_data(j),
        expert=expert, dagger_rounds=int(ml.dagger_rounds) if dagger else 0)
    learn_seconds = time.perf_counter() - start
    evaluation = runner.with_control(control).evaluate(model)
    payload = {"settings": settings,
               "model": model_payload(method, model) if learns_model else None,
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
        return runner, None, ppo_controller.from_checkpoint(
            hydra.utils.to_absolute_path(cfg.policy))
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
        key = row.tracking_key(name, j)
        path = runs / "tracking" / f"{key}.pt"
        evaluation = row_evaluation(cfg, suite, learners, name, j, runs)
        common = {"chain": row.chain, "iteration": j,
                  "E_pre": evaluation.E_pre if evaluation else None}
        if row.chain:  # as old as the chain's run (a resumed model keeps its code)
            common["code"] = chain_code(runs / row.chain)
        if path.is_file():  # a reference row's cache keeps the code that tracked it
            results[name] = {"code": dict(UNKNOWN_CODE), **load_checkpoint(path), **common}
            continue
        start = time.perf_counter()
        runner, model, controller = row_tracker(cfg, suite, learners, name, j, runs)
        # each protocol is kept in a partial file as it ends, so a stop loses one protocol
        partial = path.with_name(f"{key}.partial.pt")
        out = load_checkpoint(partial) if partial.is_file() else {"eval": {}}
        before = out.pop("seconds", 0.0)  # of the protocols tracked in earlier calls
        record = learners[row.chain].records[j] if row.chain and not row.tuning else None
        for push in cfg.protocols:
            if str(push) in out["eval"]:  # tracked before a stop
                continue
            if float(push) == 0.0 and evaluation:  # the chain's own evaluation
                out["eval"][str(push)] = evaluation.tracking
                out["example"] = tuple(torch.tensor(x) for x in evaluation.example)
                continue
            tracked = runner.track(model, suite.eval_refs, float(push), controller)
            out["eval"][str(push)] = tracked.metrics
            if float(push) == 0.0:
                out["example"] = (tracked.joint_pos[0], tracked.ref_joint_pos[0])
            save_checkpoint(partial, {**out, "seconds": before + time.perf_counter() - start})
            fault_point("protocol", push)
        if record and record.increment_tracking is not None:
            out["increment"] = record.increment_tracking
        elif track_increment_refs(cfg) == "all":
            out["increment"] = runner.track(model, suite.increment_refs, 0.0,
                                            controller).metrics
        out["seconds"] = before + time.perf_counter() - start
        out["code"] = CODE_VERSION
        save_checkpoint(path, out)
        partial.unlink(missing_ok=True)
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
