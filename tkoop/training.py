"""Training a world model on a trajectory dataset (TrainKoopman of Algorithm 1).

Adam (lr 1e-3) with CosineAnnealingLR over the run, slices of H + 1 steps drawn by random
replay from the dataset (:meth:`TrajectoryDataset.replay_buffer`; uniform over windows by
default, so a transition of D_incre weighs as much as one of D(0)), seeded. One epoch is
``ceil(transitions / (batch_size * H))`` minibatches, so that each transition is covered
about once per epoch.

Collapse handling (Algorithm 1, "halving J while training collapses"): a minibatch whose
loss is not finite, or exceeds ``explode_factor`` times the first epoch's mean loss, ends
the attempt; the model is rebuilt from scratch and trained again with half the epochs,
up to ``max_retries`` times. Each collapse is logged and returned in ``TrainResult``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn
from torchrl.objectives import LossModule
from tqdm import tqdm

from tkoop.data import TrajectoryDataset
from tkoop.errors import TkoopConfigError, TkoopDataError


@dataclass
class TrainConfig:
    epochs: int = 100  # J^(0), Table 5
    batch_size: int = 100  # slices per minibatch (the authors' batch)
    lr: float = 1e-3  # Table 5
    seed: int = 0
    max_retries: int = 3
    explode_factor: float = 1e3
    minibatches_per_epoch: int | None = None  # None: transitions / (batch_size * H)
    replay_weighting: str = "window"  # window: uniform over windows; trajectory: SliceSampler
    device: str = "cpu"  # cpu | cuda | cuda:<i> | auto (cuda when available): the model and
    # its minibatches; the replay buffer stays in host memory

    def validate(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise TkoopConfigError("epochs, batch_size and lr must be positive")
        resolve_device(self.device)


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA when available, else the CPU; anything else as torch reads it, with a
    clear error for a CUDA device on a machine without one."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise TkoopConfigError(f"unknown device {name!r}: use cpu, cuda, cuda:<i> or auto"
                               ) from exc
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TkoopConfigError(f"device {name!r} asked for, but torch sees no CUDA device here;"
                               f" use device=cpu or device=auto")
    return device


@dataclass
class TrainResult:
    model: nn.Module
    history: list[dict] = field(default_factory=list)  # one row per epoch
    collapses: list[str] = field(default_factory=list)
    epochs: int = 0
    seconds: float = 0.0


class TrainingCollapsed(Exception):
    """Internal: one attempt diverged."""


def _loss_total(out) -> torch.Tensor:
    return sum(v for k, v in out.items() if k.startswith("loss_"))


def train_world_model(make_model: Callable[[], nn.Module],
                      make_loss: Callable[[nn.Module], LossModule],
                      dataset: TrajectoryDataset, horizon: int, cfg: TrainConfig, *,
                      traj_ids: torch.Tensor | None = None, logger=None, log_prefix: str = "",
                      progress: bool = True) -> TrainResult:
    """Trains ``make_model()`` with ``make_loss(model)``; see the module doc."""
    cfg.validate()
    epochs = cfg.epochs
    collapses: list[str] = []
    device = resolve_device(cfg.device)
    for attempt in range(cfg.max_retries + 1):
        torch.manual_seed(cfg.seed + attempt)
        model = make_model().to(device)
        try:
            result = _train_once(model, make_loss(model), dataset, horizon, cfg, epochs,
                                 traj_ids, logger, log_prefix, progress, attempt)
            result.collapses = collapses
            return result
        except TrainingCollapsed as exc:
            message = f"attempt {attempt + 1} collapsed ({exc}); retrying with {epochs // 2 or 1} " \
                      f"epochs instead of {epochs}"
            print(f"[{log_prefix or 'train'}] {message}")
            collapses.append(message)
            epochs = max(1, epochs // 2)
    raise TkoopDataError(f"training collapsed {cfg.max_retries + 1} times: {collapses}; lower "
                         f"the learning rate or check the dataset for outliers")


def _train_once(model: nn.Module, loss_module: LossModule, dataset: TrajectoryDataset,
                horizon: int, cfg: TrainConfig, epochs: int, traj_ids, logger, prefix: str,
                progress: bool, attempt: int) -> TrainResult:
    device = resolve_device(cfg.device)
    generator = torch.Generator().manual_seed(cfg.seed + 1000 * attempt)
    buffer = dataset.replay_buffer(horizon + 1, cfg.batch_size, generator=generator,
                                   traj_ids=traj_ids, weighting=cfg.replay_weighting)
    transitions = len(buffer.storage)
    per_epoch = cfg.minibatches_per_epoch or max(1, math.ceil(
        transitions / (cfg.batch_size * horizon)))
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=epochs * per_epoch)
    result = TrainResult(model=model, epochs=epochs)
    reference = None
    start = time.perf_counter()
    bar = tqdm(range(epochs), desc=prefix or "train", unit="epoch", disable=not progress)
    for epoch in bar:
        sums: dict[str, float] = {}
        for _ in range(per_epoch):
            out = loss_module(buffer.sample().to(device))
            total = _loss_total(out)
            value = float(total.detach())
            if not math.isfinite(value):
                raise TrainingCollapsed(f"loss {value} at epoch {epoch + 1}")
            if reference is not None and value > cfg.explode_factor * reference:
                raise TrainingCollapsed(f"loss {value:.3g} > {cfg.explode_factor:g} x the first "
                                        f"epoch's {reference:.3g} at epoch {epoch + 1}")
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            optimizer.step()
            scheduler.step()
            for key, val in out.items():
                sums[key] = sums.get(key, 0.0) + float(val.detach())
            sums["loss"] = sums.get("loss", 0.0) + value
        row = {k: v / per_epoch for k, v in sums.items()}
        row.update(epoch=epoch + 1, lr=scheduler.get_last_lr()[0])
        if reference is None:
            reference = row["loss"]
        result.history.append(row)
        bar.set_postfix(loss=f"{row['loss']:.4g}")
        if logger is not None:
            logger.log_metrics({f"{prefix}/{k}": v for k, v in row.items()}, step=epoch + 1)
    result.seconds = time.perf_counter() - start
    return result
