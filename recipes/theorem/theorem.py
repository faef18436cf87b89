"""The theorem check of Appendix C.2 (Figure 7): E_pre against the number of samples m at a
fixed latent dimension n, and against n at a fixed m.

    python recipes/theorem/theorem.py                          # Flat-G1, CPU scale
    python recipes/theorem/theorem.py --config-name flat-go2   # any suite's D(0)

Each point trains the incremental method's model (Eq. 6, Table 5's network) from scratch on
the first m transitions of a seeded order of D(0)'s training trajectories (whole
trajectories), with latent dimension n, and measures E_pre(k) on the held-out D(0)
trajectories (Section 4.1's units). Every point takes the same number of gradient steps
(``train.epochs`` x ``train.minibatches_per_epoch``), so a smaller m is not also trained
less. Resumable: each model is saved in ``out_dir/models/`` (ignored by git), and each
measured point in ``out_dir/points.json`` with the settings and the dataset it was measured
with (committed beside the figures, so a later sitting without the models goes on from the
points already measured; resuming with other settings is refused). Writes ``theorem.csv``,
``theorem.md`` and ``theorem.png`` (E_pre(1) and E_pre(15) against m, and against n).
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import TYPE_CHECKING

import hydra
from omegaconf import DictConfig, OmegaConf

from tkoop.errors import TkoopConfigError
from tkoop.experiment import TheoremConfig, check_config
from tkoop.experiment.recipe_configs import require_initial_dataset

if TYPE_CHECKING:
    import torch

    from tkoop.data import TrajectoryDataset


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.TheoremConfig`), the dataset D(0) (its metadata: a sweep's m
    beyond every transition it holds is refused), and an ``out_dir`` whose ``points.json``
    was measured with other settings or on other data."""
    check_config(cfg, TheoremConfig)
    dataset = pathlib.Path(hydra.utils.to_absolute_path(cfg.dataset))
    meta = require_initial_dataset("dataset", cfg.dataset, dataset)
    held = int(meta["num_steps"]) - int(meta["num_trajectories"])  # every transition of D(0)
    asked = {**{f"ms[{i}]": int(m) for i, m in enumerate(cfg.ms)},
             **({"fixed_m": int(cfg.fixed_m)} if cfg.fixed_m is not None and cfg.ns else {})}
    beyond = {k: m for k, m in asked.items() if m > held}
    if beyond:
        raise TkoopConfigError(f"{', '.join(f'{k} = {m}' for k, m in beyond.items())}: "
                               f"{dataset} holds {held} transitions in all (its training "
                               f"split fewer): lower ms / fixed_m or collect more")
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    measured_points(out / "points.json", settings_of(cfg, meta["chunks"]))


def settings_of(cfg: DictConfig, chunks: list[dict]) -> dict:
    """What a measured point depends on: the config without :data:`FREE_KEYS` and the
    dataset's chunk hashes."""
    settings = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items()
                if k not in FREE_KEYS}
    settings["dataset_chunks"] = [c["sha256"] for c in chunks]
    return settings


def first_transitions(dataset: TrajectoryDataset, ids: torch.Tensor, m: int) -> torch.Tensor:
    """The trajectory ids (a prefix of ``ids``) whose transitions first reach ``m``."""
    import torch

    lengths = torch.bincount(dataset.rows.get("traj_id"))[ids] - 1
    count = int(torch.searchsorted(lengths.cumsum(0), torch.tensor(m)).item()) + 1
    if count > len(ids):
        raise TkoopConfigError(f"m = {m} transitions asked for, D(0)'s training split has "
                               f"{int(lengths.sum())}: lower ms / fixed_m or collect more")
    return ids[:count]


def points(cfg: DictConfig, available: int) -> list[tuple[str, int, int]]:
    """(sweep, m, n) of every point: m over ``ms`` at ``fixed_n``, n over ``ns`` at
    ``fixed_m`` (null: every training transition)."""
    fixed_m = available if cfg.fixed_m is None else int(cfg.fixed_m)
    return ([("m", int(m), int(cfg.fixed_n)) for m in cfg.ms]
            + [("n", fixed_m, int(n)) for n in cfg.ns])


# config keys that change no E_pre: a resumed sweep may differ in these (and in the sweeps'
# lists: a point is named by its m and n)
FREE_KEYS = ("progress", "threads", "out_dir", "hydra", "ms", "ns", "fixed_m", "fixed_n",
             "dataset")


def measured_points(path: pathlib.Path, settings: dict) -> dict[str, dict]:
    """The points recorded in ``points.json`` ({"m<m>_n<n>": row}), after checking that
    they were measured with ``settings`` (the config without :data:`FREE_KEYS`, and the
    dataset's chunk hashes)."""
    if not path.is_file():
        return {}
    try:
        saved = json.loads(path.read_text())
        recorded_settings, recorded = saved["settings"], saved["points"]
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise TkoopConfigError(f"{path} is not a theorem check's points file ({error}): "
                               "delete it to measure every point again") from error
    changed = sorted(k for k in set(recorded_settings) | set(settings)
                     if recorded_settings.get(k) != settings.get(k))
    if changed:
        raise TkoopConfigError(f"{path} holds points measured with other settings ({changed} "
                               "differ): use another out_dir, or delete it (and models/) to "
                               "measure again")
    return recorded


@hydra.main(config_path="config", config_name="flat-g1", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before anything heavy is imported or out_dir made
    import torch

    from tkoop.atomic import write_json_atomic
    from tkoop.data import TrajectoryDataset
    from tkoop.methods import (
        MethodConfig,
        build_loss,
        build_model,
        dataset_statistics,
        load_model,
        model_payload,
    )
    from tkoop.metrics import kstep_prediction_error
    from tkoop.rl import load_checkpoint, save_checkpoint
    from tkoop.training import TrainConfig, train_world_model

    torch.set_num_threads(int(cfg.threads))
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    dataset = TrajectoryDataset.load(hydra.utils.to_absolute_path(cfg.dataset))
    train_ids, held_ids = dataset.split_ids(cfg.held_out, seed=int(cfg.train.seed))
    order = train_ids[torch.randperm(len(train_ids),
                                     generator=torch.Generator().manual_seed(int(cfg.seed)))]
    held_out = dataset.trajectories(held_ids)
    method_cfg = MethodConfig(**cfg.model)
    # one normalisation for every point
    stats = dataset_statistics(dataset, train_ids, method_cfg.state_std_floor)
    state_dim, action_dim = dataset.meta.state_layout["dim"], dataset.meta.action_dim
    available = int((torch.bincount(dataset.rows.get("traj_id"))[train_ids] - 1).sum())
    settings = settings_of(cfg, dataset.meta.chunks)
    recorded = measured_points(out / "points.json", settings)
    (out / "models").mkdir(parents=True, exist_ok=True)
    rows = []
    for sweep, m, n in points(cfg, available):
        name = f"m{m}_n{n}"
        if name in recorded:  # measured in an earlier call, maybe in another checkout
            rows.append({"sweep": sweep, **recorded[name]})
            continue
        path = out / "models" / f"{name}.pt"
        start = time.perf_counter()
        if path.is_file():
            model = load_model(load_checkpoint(path))
        else:
            ids = first_transitions(dataset, order, m)
            result = train_world_model(
                lambda n=n: build_model("incremental", state_dim, action_dim, method_cfg,
                                        stats, latent_dim=n, seed=int(cfg.train.seed)),
                lambda model: build_loss("incremental", model, method_cfg), dataset,
                int(cfg.horizon), TrainConfig(**cfg.train), traj_ids=ids,
                log_prefix=f"m={m} n={n}", progress=bool(cfg.progress))
            model = result.model
            save_checkpoint(path, model_payload("incremental", model, summary={
                "m": m, "n": n, "trajectories": len(ids), "epochs": result.epochs,
                "final_loss": result.history[-1]["loss"]}))
        epre = kstep_prediction_error(model.eval(), held_out, ks=tuple(cfg.ks))
        recorded[name] = {"m": m, "n": n, **{f"E_pre({k})": v for k, v in epre.items()}}
        rows.append({"sweep": sweep, **recorded[name]})
        write_json_atomic(out / "points.json", {"settings": settings, "points": recorded})
        print(f"{sweep}: m {m}, n {n}: E_pre(1) {epre[1]:.4f}, E_pre(15) {epre[15]:.4f} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
    write_outputs(rows, list(cfg.ks), out, f"{cfg.suite} ({cfg.scale} scale)")
    print(json.dumps({"out_dir": str(out), "points": len(rows)}))


def write_outputs(rows: list[dict], ks: list[int], out: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tkoop.atomic import savefig_atomic
    from tkoop.tables import frame, write_table

    keys = ["sweep", "m", "n", *[f"E_pre({k})" for k in ks]]
    cells = [[r["sweep"], r["m"], r["n"], *[f"{r[k]:.4f}" for k in keys[3:]]] for r in rows]
    write_table(frame(["sweep", "m (transitions)", "n", *keys[3:]], cells), out / "theorem",
                f"# Theorem check (Appendix C.2, Figure 7), {title}",
                csv_table=frame(keys, [[r[k] for k in keys] for r in rows]))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, sweep, label in ((axes[0], "m", "samples m (transitions)"),
                             (axes[1], "n", "latent dimension n")):
        part = [r for r in rows if r["sweep"] == sweep]
        x = [r[sweep] for r in part]
        for k in (ks[0], ks[-1]):
            ax.plot(x, [r[f"E_pre({k})"] for r in part], marker="o", label=f"E_pre({k})")
        fixed = f"n = {part[0]['n']}" if sweep == "m" and part else \
            f"m = {part[0]['m']}" if part else ""
        ax.set(xlabel=label, ylabel="E_pre", title=f"{title}: {fixed}")
        if sweep == "m":
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    savefig_atomic(fig, out / "theorem.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
