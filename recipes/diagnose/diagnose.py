"""Controlled experiments on a suite's trained models: one change per row (Flat-Go2 diagnosis).

    python recipes/diagnose/diagnose.py                       # the rows of config/flat-go2.yaml
    python recipes/diagnose/diagnose.py only=[reference_box]  # some rows

Each row names a trained model (a checkpoint of the reproduction's run folder, e.g.
``incremental/models/T0.pt``) and dotted overrides of the reproduction's config (controller
side: ``tracking.bounds``, ``control.S``, ``tracking.reference_key``, ...), or retrains one
iteration of a chain on that iteration's own D(j) and latent size with the overrides applied
to the training (``retrain: {chain: incremental, iteration: 1}`` with ``train.seed``,
``normalization``, ``train.replay_weighting``, ``train.epochs``, ...; the model is saved in
``out_dir/models/<row>.pt``), or refits a model's (A, B) by least squares on its own lift
(``refit: {transitions: 150000, ridge: 1.0e-6}``, transitions of D(0)'s training split:
:mod:`tkoop.models.least_squares`). Every row tracks
the same references with the same seeds: the held-out evaluation references under each of
``protocols`` and the increment windows (plain), which are the set to choose settings on
(the evaluation references only report). Per row: T_sur with its 95 % bootstrap interval,
the share of robots that fell and survival counting falls (``T_sur_or_fall``), E_JrPE,
E_JrAE, the share of unconverged QP solves and of unstable simulations, and the model's
E_pre(1) and E_pre(15) on held-out D(0). Fixed controllers instead of a model
(``controller:``): ``replay`` (the reference actions), ``box_center``, ``ppo`` (the walking
policy that made the references).

Resumable: each finished row is saved in ``out_dir/rows/<name>.json`` and skipped on rerun
(delete the file to redo a row). Writes ``out_dir/diagnosis.md`` and ``diagnosis.csv``.
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import TYPE_CHECKING

import hydra
from omegaconf import DictConfig, OmegaConf

from tkoop.errors import TkoopConfigError
from tkoop.experiment import DiagnoseConfig, ReproduceConfig, check_config
from tkoop.experiment.configs import REPRODUCE_CONFIGS, load_reproduce_config
from tkoop.experiment.recipe_configs import missing_input
from tkoop.experiment.rows import CHAINS

if TYPE_CHECKING:
    import torch

REPRODUCE = REPRODUCE_CONFIGS.parent


def row_config(base: DictConfig, row: DictConfig) -> DictConfig:
    """``base`` with a row's dotted ``overrides``."""
    return OmegaConf.merge(base, OmegaConf.from_dotlist(
        [f"{k}={v}" for k, v in (row.get("overrides") or {}).items()]))


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.DiagnoseConfig`), the reproduction's config with
    ``reproduce_overrides`` and with each row's ``overrides`` (against
    :class:`tkoop.experiment.ReproduceConfig`), the reproduction's datasets, and for each
    row still to compute its model file (read, ``weights_only=True``), its chain's state
    (``retrain``: the iteration must exist) or the walking policy (``controller: ppo``)."""
    check_config(cfg, DiagnoseConfig)
    if not (REPRODUCE / "config" / f"{cfg.reproduce_config}.yaml").is_file():
        raise missing_input("reproduce_config", cfg.reproduce_config,
                            REPRODUCE / "config" / f"{cfg.reproduce_config}.yaml",
                            "reproduction config", "name one of recipes/reproduce/config/")
    base = load_reproduce_config(cfg.reproduce_config, list(cfg.reproduce_overrides))
    try:
        check_config(base, ReproduceConfig)
    except TkoopConfigError as error:
        raise TkoopConfigError(f"reproduce_config = {cfg.reproduce_config} with "
                               f"reproduce_overrides = {list(cfg.reproduce_overrides)}: "
                               f"{error}") from None
    for name, row in cfg.rows.items():
        try:
            check_config(row_config(base, row), ReproduceConfig)
        except TkoopConfigError as error:
            raise TkoopConfigError(f"rows.{name}.overrides: {error}") from None
    absolute = lambda value: pathlib.Path(hydra.utils.to_absolute_path(value))
    data = absolute(base.datasets.out_dir)
    for kind in ("initial", "references"):
        if not (data / kind / "metadata.json").is_file():
            raise missing_input(f"datasets.out_dir of reproduce_config {cfg.reproduce_config}",
                                base.datasets.out_dir, data / kind, "dataset (metadata.json)",
                                "run the reproduction first (it builds them)")
    runs, out = absolute(base.out_dir) / "runs", absolute(cfg.out_dir)
    names = list(cfg.only) if cfg.get("only") else list(cfg.rows)
    hint = (f"run the reproduction ({cfg.reproduce_config}, "
            f"{' '.join(cfg.reproduce_overrides) or 'no overrides'}) first")
    files = []  # (key, value, path, hint) of each checkpoint a row still to compute reads
    for name in names:
        row = cfg.rows[name]
        if (out / "rows" / f"{name}.json").is_file():
            continue  # computed in an earlier call
        if row.get("model"):
            files.append((f"rows.{name}.model", row.model, runs / row.model, hint))
        elif row.get("retrain") and not (out / "models" / f"{name}.pt").is_file():
            chain = str(row.retrain.chain)
            for needed in (["incremental"] if chain != "incremental" else []) + [chain]:
                if not (runs / needed / "state.json").is_file():
                    raise missing_input(f"rows.{name}.retrain.chain", chain,
                                        runs / needed / "state.json", "chain state", hint)
            records = json.loads((runs / chain / "state.json").read_text()).get("records", [])
            if int(row.retrain.iteration) >= len(records):
                raise TkoopConfigError(f"rows.{name}.retrain.iteration = "
                                       f"{row.retrain.iteration}: chain {chain} has "
                                       f"{len(records)} iteration(s) in {runs}; {hint}")
        elif row.get("controller") == "ppo":
            files.append((f"policy of reproduce_config {cfg.reproduce_config}", base.policy,
                          absolute(base.policy), "train one with recipes/ppo/train.py"))
    for key, value, path, why in files:
        if not path.is_file():
            raise missing_input(key, value, path, "checkpoint", why)
    if files:
        from tkoop.rl.checkpoint import load_checkpoint

        for _, _, path, _ in files:
            load_checkpoint(path)  # a corrupt, truncated or unsafe file: refused now


def box_center_controller(td) -> torch.Tensor:
    """No model: the centre of each reference's action box, held (what the box alone does)."""
    return 0.5 * (td["action_low"] + td["action_high"])


def controllers() -> dict:
    """The fixed controllers (no model) a row may name."""
    from tkoop.tracking import replay_controller

    return {"replay": replay_controller, "box_center": box_center_controller}


def retrained(base: DictConfig, cfg: DictConfig, suite, runs: pathlib.Path, spec: DictConfig,
              path: pathlib.Path) -> torch.nn.Module:
    """Iteration ``spec.iteration`` of chain ``spec.chain``, trained again on its own D(j)
    with ``cfg``'s training settings (``base``: the reproduction's, which made the chain)."""
    from tkoop.experiment.chains import chain_learner, runner_for
    from tkoop.methods import load_model, model_payload
    from tkoop.rl import load_checkpoint, save_checkpoint

    if path.is_file():
        return load_model(load_checkpoint(path))
    learners: dict = {}
    if spec.chain != "incremental":  # the ablations start from Algorithm 1's T(0)
        learners["incremental"] = chain_learner(base, suite, runs, "incremental", {})
    learner = chain_learner(base, suite, runs, str(spec.chain), learners)
    j = int(spec.iteration)
    if j >= len(learner.records):
        raise TkoopConfigError(f"chain {spec.chain} has {len(learner.records)} iteration(s) in "
                               f"{runs}: run the reproduction first")
    data, ids = learner.training_data(j)
    method = CHAINS[str(spec.chain)].method
    model, summary = runner_for(cfg, suite, method).train(learner.records[j].latent_dim, data,
                                                          ids, iteration=j)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, {**model_payload(method, model), "summary": summary})
    return model


def refit(model: torch.nn.Module, suite, spec: DictConfig, seed: int) -> torch.nn.Module:
    """``model`` with (A, B) refit on about ``spec.transitions`` transitions of D(0)'s
    training split (whole trajectories in a seeded order)."""
    from tkoop.models.least_squares import refit_linear_operators, sample_transitions

    x0, u0, x1 = sample_transitions(suite.initial, suite.train_ids, int(spec.transitions), seed)
    return refit_linear_operators(model, x0, u0, x1, ridge=float(spec.get("ridge", 1e-6)))


def run_row(base: DictConfig, suite, runs: pathlib.Path, row: DictConfig, protocols: list,
            ks: tuple[int, ...], increment_windows: int, model_path: pathlib.Path) -> dict:
    from tkoop.experiment.chains import runner_for
    from tkoop.methods import load_model
    from tkoop.metrics import kstep_prediction_error
    from tkoop.storage import ChainStore
    from tkoop.tracking import ppo_controller

    cfg = row_config(base, row)
    method = str(row.get("method", "incremental"))
    controller = None
    if row.get("controller") == "ppo":  # the walking policy that made the references
        controller = ppo_controller.from_checkpoint(hydra.utils.to_absolute_path(base.policy))
    elif row.get("controller"):
        controller = controllers()[row.controller]
    model, epre = None, {}
    if controller is None:
        model = (retrained(base, cfg, suite, runs, row.retrain, model_path)
                 if row.get("retrain")
                 else load_model(ChainStore.load_model_file(runs / row.model)))
        if row.get("refit"):
            model = refit(model, suite, row.refit, int(base.seed))
        model.eval()
        epre = kstep_prediction_error(model, suite.held_out, ks=ks, normalizer=suite.normalizer)
    runner = runner_for(cfg, suite, method)
    source = (f"{row.retrain.chain} T({row.retrain.iteration}) retrained"
              if row.get("retrain") else row.get("model") or row.controller)
    if row.get("refit"):
        source += f", (A, B) refit by least squares on {int(row.refit.transitions)} transitions"
    out = {"model": str(source), "method": method,
           "overrides": (OmegaConf.to_container(row.overrides) if row.get("overrides") else {}),
           "E_pre": {str(k): float(v) for k, v in epre.items()}, "tracking": {}}
    start = time.perf_counter()
    for push in protocols:
        out["tracking"][f"eval, push {float(push)}"] = runner.track(
            model, suite.eval_refs, float(push), controller).metrics
    windows = suite.increment_refs[:int(increment_windows)]
    out["tracking"]["increment, push 0.0"] = runner.track(model, windows, 0.0,
                                                          controller).metrics
    out["seconds"] = time.perf_counter() - start
    return out


def write_table(results: dict, out: pathlib.Path, title: str) -> None:
    from tkoop.reporting import fall_cells
    from tkoop.tables import frame, write_table

    sets = sorted({s for r in results.values() for s in r["tracking"]},
                  key=lambda s: (not s.startswith("increment"), s))
    header = ["row", "change"]
    for s in sets:  # beside the paper's T_sur: the robots that fell (base below the spec's
        # fall height or tilted past 60 degrees) and survival counting falls (tkoop.tracking)
        header += [f"T_sur ({s})", f"T_sur 95% CI ({s})", f"fell ({s})",
                   f"T_sur_or_fall 95% CI ({s})"]
    header += ["E_JrPE (eval plain)", "E_JrAE (eval plain)", "E_JrAE survived (eval plain)",
               "QP unconverged share", "unstable share", "E_pre(1)", "E_pre(15)"]
    rows = []
    for name, r in results.items():
        change = ", ".join(f"{k}={v}" for k, v in r["overrides"].items()) or "(none)"
        line = [name, f"{r['model']}: {change}"]
        for s in sets:
            m = r["tracking"].get(s)
            line += ([f"{m['T_sur']:.1f}", f"[{m['T_sur_ci'][0]:.1f}, {m['T_sur_ci'][1]:.1f}]"]
                     if m else ["", ""])
            line += fall_cells(m) if m else ["", ""]
        plain = r["tracking"]["eval, push 0.0"]
        worst = max(m.get("qp_unconverged_share", 0.0) for m in r["tracking"].values())
        epre = r["E_pre"]
        line += [f"{plain['E_JrPE']:.4f}", f"{plain['E_JrAE']:.1f}",
                 f"{plain['E_JrAE_survived']:.1f}", f"{worst:.2e}",
                 f"{plain['unstable_share']:.3f}",
                 f"{epre['1']:.4f}" if epre else "",
                 f"{epre[str(max(int(k) for k in epre))]:.4f}" if epre else ""]
        rows.append(line)
    write_table(frame(header, rows), out / "diagnosis", title)


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before anything heavy is imported or out_dir made
    import torch

    from tkoop.atomic import write_json_atomic
    from tkoop.experiment.chains import suite_of

    torch.set_num_threads(int(cfg.threads))
    base = load_reproduce_config(cfg.reproduce_config, list(cfg.reproduce_overrides))
    base.progress = False
    suite = suite_of(base)
    runs = pathlib.Path(hydra.utils.to_absolute_path(base.out_dir)) / "runs"
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    (out / "rows").mkdir(parents=True, exist_ok=True)
    results = {}
    names = list(cfg.only) if cfg.get("only") else list(cfg.rows)
    for name in cfg.rows:
        path = out / "rows" / f"{name}.json"
        if path.is_file():
            results[name] = json.loads(path.read_text())
        elif name in names:
            results[name] = run_row(base, suite, runs, cfg.rows[name], list(cfg.protocols),
                                    tuple(base.ks), int(cfg.increment_windows),
                                    out / "models" / f"{name}.pt")
            write_json_atomic(path, results[name])
        else:
            continue
        t = results[name]["tracking"]
        print(f"{name}: " + ", ".join(f"{s} {m['T_sur']:.1f}" for s, m in t.items()), flush=True)
    write_table(results, out, f"Diagnosis, {base.suite} ({base.scale} scale, seed {base.seed}, "
                f"{suite.eval_refs.shape[0]} held-out references, "
                f"the first {min(int(cfg.increment_windows), suite.increment_refs.shape[0])} "
                f"of {suite.increment_refs.shape[0]} increment windows)")
    print(f"table: {out}/diagnosis.md")


if __name__ == "__main__":
    main()
