"""Trains each method's world model on D(0) and reports E_pre(k) (Section 4.2, Figure 2).

    python recipes/koopman/train.py                       # Flat-Go2, CPU scale
    python recipes/koopman/train.py methods=[incremental] train.epochs=5
    torchrun --nproc_per_node 2 recipes/koopman/train.py  # data-parallel (gloo on CPU,
    torchrun --nproc_per_node 4 recipes/koopman/train.py train.device=cuda  # nccl on GPU)

Under ``torchrun`` every process trains on its shard of each global minibatch
(``train.batch_size`` windows; tkoop.training) and only rank 0 writes files.

Writes to ``out_dir``: ``models/<method>.pt``, ``kstep.md``, ``kstep.csv``, ``kstep.png``
and ``metrics.json``. A method whose model file exists is not trained again (delete the
file to retrain), so an interrupted run picks up at the method it was training.
"""

from __future__ import annotations

import json
import os
import pathlib
import time

import hydra
from omegaconf import DictConfig, OmegaConf

from tkoop.experiment import KoopmanConfig, check_config
from tkoop.experiment.recipe_configs import require_initial_dataset

NAMES = {"incremental": "Ours T(0)", "dkrl": "DKRL", "dkac": "DKAC",
         "dkuc": "DKUC", "nndm": "NNDM"}


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.KoopmanConfig`) and the dataset D(0) it trains on."""
    check_config(cfg, KoopmanConfig)
    dataset = pathlib.Path(hydra.utils.to_absolute_path(cfg.dataset))
    require_initial_dataset("dataset", cfg.dataset, dataset)


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before torch is imported, any process group or folder made
    import torch

    from tkoop.training import resolve_device

    torch.set_num_threads(int(cfg.threads))
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:  # launched by torchrun
        import torch.distributed as dist

        device = resolve_device(str(cfg.train.get("device", "cpu")))
        if device.type == "cuda":
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    try:
        run(cfg)
    finally:
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()


def run(cfg: DictConfig) -> None:
    from torchrl.record.loggers import get_logger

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
    from tkoop.training import TrainConfig, distributed_rank, train_world_model

    writer = distributed_rank()[0] == 0  # only rank 0 writes
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    (out / "models").mkdir(parents=True, exist_ok=True)
    dataset = TrajectoryDataset.load(hydra.utils.to_absolute_path(cfg.dataset))
    train_ids, held_ids = dataset.split_ids(cfg.held_out, seed=int(cfg.train.seed))
    method_cfg = MethodConfig(**cfg.model)
    # normalisation from the training split
    stats = dataset_statistics(dataset, train_ids, method_cfg.state_std_floor)
    held_out = dataset.trajectories(held_ids)
    state_dim, action_dim = dataset.meta.state_layout["dim"], dataset.meta.action_dim
    logger = None
    if cfg.logger.backend and writer:
        logger = get_logger(cfg.logger.backend, logger_name=str(out / "logs"),
                            experiment_name=f"koopman-{cfg.suite}-{cfg.scale}",
                            wandb_kwargs={"project": cfg.logger.project, "group": cfg.suite,
                                          "mode": "offline",
                                          "config": OmegaConf.to_container(cfg, resolve=True)})
    results = {}
    for method in cfg.methods:
        path = out / "models" / f"{method}.pt"
        start = time.perf_counter()
        if path.is_file():
            payload = load_checkpoint(path)
            model, summary = load_model(payload), payload["summary"]
            print(f"{method}: loaded {path}")
        else:
            train_cfg = TrainConfig(**cfg.train)
            result = train_world_model(
                lambda m=method: build_model(m, state_dim, action_dim, method_cfg, stats,
                                             seed=int(cfg.train.seed)),
                lambda model, m=method: build_loss(m, model, method_cfg), dataset,
                int(cfg.horizon), train_cfg, traj_ids=train_ids, logger=logger,
                log_prefix=method)
            model = result.model
            summary = {"epochs": result.epochs, "collapses": result.collapses,
                       "train_seconds": result.seconds, "final_loss": result.history[-1]["loss"],
                       "history": result.history}
        model.eval()
        epre = kstep_prediction_error(model, held_out, ks=tuple(cfg.ks))
        summary["E_pre"] = {str(k): v for k, v in epre.items()}
        if writer and not path.is_file():
            save_checkpoint(path, model_payload(method, model, summary=summary,
                                                dataset=str(dataset.path)))
        results[method] = summary
        print(f"{method}: E_pre {json.dumps(summary['E_pre'])} "
              f"({time.perf_counter() - start:.0f} s)")
    if not writer:
        return
    write_tables(results, list(cfg.ks), out, f"{cfg.suite} ({cfg.scale} scale)")
    meta = {"suite": cfg.suite, "scale": cfg.scale, "dataset": dataset.describe(),
            "held_out_trajectories": len(held_ids),
            "methods": {m: {k: v for k, v in s.items() if k != "history"}
                        for m, s in results.items()}}
    write_json_atomic(out / "metrics.json", meta)
    print(json.dumps({"out_dir": str(out), **{m: s["E_pre"] for m, s in results.items()}}))


def write_tables(results: dict, ks: list[int], out: pathlib.Path, title: str) -> None:
    """kstep.md / kstep.csv (one row per method) and kstep.png (E_pre against k)."""
    from tkoop.reporting import plot_kstep, write_kstep_table

    epre = {m: s["E_pre"] for m, s in results.items()}
    write_kstep_table(epre, ks, out / "kstep", f"k-step prediction error, held-out D(0), "
                      f"{title}", NAMES)
    plot_kstep(epre, ks, out / "kstep.png", f"k-step prediction error, {title}", NAMES)


if __name__ == "__main__":
    main()
