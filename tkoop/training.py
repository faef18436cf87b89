"""Training a world model on a trajectory dataset (TrainKoopman of Algorithm 1).

Adam (lr 1e-3) with CosineAnnealingLR over the run, slices of H + 1 steps drawn by random
replay from the dataset (:meth:`TrajectoryDataset.replay_buffer`; uniform over windows by
default, so a transition of D_incre weighs as much as one of D(0)), seeded. One epoch is
``ceil(transitions / (batch_size * H))`` minibatches, so that each transition is covered
about once per epoch.

Several processes (``torchrun --nproc_per_node W ...``, ``torch.distributed`` initialised
by the caller: gloo on CPU, nccl on GPU): every rank draws the same global minibatch of
``batch_size`` windows from the same seeded sampler and trains on its shard
``batch[rank::W]`` through :class:`~torch.nn.parallel.DistributedDataParallel`, which
averages the gradients; as each loss is a mean over its windows, the update equals the
single-process one on the whole minibatch (up to the order of float sums). Logged losses
and the collapse test use the mean over ranks, so every rank takes the same decisions.

Collapse handling (Algorithm 1, "halving J while training collapses"): a minibatch whose
loss is not finite, or exceeds ``explode_factor`` times the first epoch's mean loss, ends
the attempt; the model is rebuilt from scratch and trained again with half the epochs,
up to ``max_retries`` times. Each collapse is logged and returned in ``TrainResult``.

Resumable within a run (``checkpoint=path``): after every epoch the whole training state
(the loss module with its model, Adam, the cosine schedule, the replay sampler's generator,
torch's global generator, the history, the attempt and its epoch count) is written
atomically to ``path``; a call with the same ``path`` continues after the last finished
epoch and ends with the same parameters as an uninterrupted run, bit for bit in one
process (under DDP a resumed run's gradient buckets may sum in another order); a stop
loses at most one epoch. A finished run leaves its last state there, so a call after the
result was lost (killed before the caller saved the model) returns it without training;
the caller deletes the file once the model is saved. A file written for another training
(other dataset size, model or loss parameters (names and shapes), epochs, batch, learning
rate, seed or retry settings) is refused with an error. Under ``torchrun`` rank 0 reads
the file and sends it to the other ranks, so all resume from the same epoch.
"""

from __future__ import annotations

import math
import os
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn
from torchrl.objectives import LossModule
from tqdm import tqdm

from tkoop.data import TrajectoryDataset
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.rl.checkpoint import fault_point, load_checkpoint, save_checkpoint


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


def distributed_rank() -> tuple[int, int]:
    """(rank, world size) of data-parallel training: those of ``torch.distributed`` when it
    is initialised, else (0, 1)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


class _Objective(nn.Module):
    """A loss module as (total, every output stacked): the tensors DDP looks for in the
    outputs (it does not look inside a TensorDict)."""

    def __init__(self, loss_module: LossModule) -> None:
        super().__init__()
        self.loss_module = loss_module

    def forward(self, batch) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
        out = self.loss_module(batch)
        keys = list(out.keys())
        return _loss_total(out), torch.stack([out[k].reshape(()) for k in keys]), keys


def _mean_over_ranks(values: torch.Tensor, world: int) -> torch.Tensor:
    if world > 1:
        import torch.distributed as dist

        values = values.clone()
        dist.all_reduce(values)
        values /= world
    return values


def _loss_total(out) -> torch.Tensor:
    return sum(v for k, v in out.items() if k.startswith("loss_"))


def train_world_model(make_model: Callable[[], nn.Module],
                      make_loss: Callable[[nn.Module], LossModule],
                      dataset: TrajectoryDataset, horizon: int, cfg: TrainConfig, *,
                      traj_ids: torch.Tensor | None = None, logger=None, log_prefix: str = "",
                      progress: bool = True,
                      checkpoint: str | os.PathLike | None = None) -> TrainResult:
    """Trains ``make_model()`` with ``make_loss(model)``; see the module doc
    (``checkpoint``: the file that makes the run resumable epoch by epoch)."""
    cfg.validate()
    epochs = cfg.epochs
    collapses: list[str] = []
    device = resolve_device(cfg.device)
    saved = _load_partial_on_every_rank(checkpoint, cfg, horizon)
    first_attempt = 0
    if saved is not None:
        first_attempt, epochs, collapses = saved["attempt"], saved["epochs"], saved["collapses"]
    for attempt in range(first_attempt, cfg.max_retries + 1):
        torch.manual_seed(cfg.seed + attempt)
        model = make_model().to(device)
        try:
            result = _train_once(model, make_loss(model), dataset, horizon, cfg, epochs,
                                 traj_ids, logger, log_prefix, progress, attempt,
                                 checkpoint, collapses, saved if attempt == first_attempt
                                 else None)
            result.collapses = collapses
            return result
        except TrainingCollapsed as exc:
            message = (f"attempt {attempt + 1} collapsed ({exc}); retrying with "
                       f"{epochs // 2 or 1} epochs instead of {epochs}")
            print(f"[{log_prefix or 'train'}] {message}")
            collapses.append(message)
            epochs = max(1, epochs // 2)
    raise TkoopDataError(f"training collapsed {cfg.max_retries + 1} times: {collapses}; lower "
                         f"the learning rate or check the dataset for outliers")


def _fingerprint(cfg: TrainConfig, horizon: int, transitions: int | None = None) -> dict:
    """What a partial run must share with the call that resumes it."""
    out = {"epochs": cfg.epochs, "batch_size": cfg.batch_size, "lr": cfg.lr,
           "seed": cfg.seed, "horizon": horizon, "replay_weighting": cfg.replay_weighting,
           "minibatches_per_epoch": cfg.minibatches_per_epoch,
           "max_retries": cfg.max_retries, "explode_factor": cfg.explode_factor}
    if transitions is not None:
        out["transitions"] = transitions
    return out


def _load_partial_on_every_rank(path, cfg: TrainConfig, horizon: int) -> dict | None:
    """:func:`_load_partial` on rank 0, broadcast to the others (one process: just read)."""
    rank, world = distributed_rank()
    saved = _load_partial(path, cfg, horizon) if rank == 0 else None
    if world > 1 and path is not None:
        import torch.distributed as dist

        box = [saved]
        dist.broadcast_object_list(box, src=0)
        saved = box[0]
    return saved


def _load_partial(path, cfg: TrainConfig, horizon: int) -> dict | None:
    if path is None or not pathlib.Path(path).is_file():
        return None
    saved = load_checkpoint(path)
    if saved.get("kind") != "train_world_model":
        raise TkoopDataError(f"{path} is not a partial training run of train_world_model; "
                             f"delete it or pass another checkpoint path")
    expected = _fingerprint(cfg, horizon)
    defaults = _fingerprint(TrainConfig(), horizon)  # for fields added after it was written
    found = {k: saved["fingerprint"].get(k, defaults[k]) for k in expected}
    if found != expected:
        raise TkoopConfigError(f"{path} holds a partial training run with other settings "
                               f"({found}, this call: {expected}); delete it to train "
                               f"from scratch with these settings")
    return saved


def _save_partial(path, cfg: TrainConfig, horizon: int, transitions: int, attempt: int,
                  epochs: int, collapses: list[str], loss_module: nn.Module, optimizer,
                  scheduler, generator: torch.Generator, result: TrainResult,
                  reference: float | None, seconds: float) -> None:
    save_checkpoint(path, {
        "kind": "train_world_model", "fingerprint": _fingerprint(cfg, horizon, transitions),
        "attempt": attempt, "epochs": epochs, "collapses": list(collapses),
        "epoch": len(result.history), "loss_module": loss_module.state_dict(),
        "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
        "generator": generator.get_state(), "torch_rng": torch.get_rng_state(),
        "history": result.history, "reference": reference, "seconds": seconds})


def _train_once(model: nn.Module, loss_module: LossModule, dataset: TrajectoryDataset,
                horizon: int, cfg: TrainConfig, epochs: int, traj_ids, logger, prefix: str,
                progress: bool, attempt: int, checkpoint=None,
                collapses: tuple[str, ...] | list[str] = (),
                saved: dict | None = None) -> TrainResult:
    device = resolve_device(cfg.device)
    rank, world = distributed_rank()
    trainer = _Objective(loss_module)
    if world > 1:
        if cfg.batch_size % world:
            raise TkoopConfigError(f"batch_size {cfg.batch_size} (the global minibatch) must be "
                                   f"a multiple of the {world} processes")
        from torch.nn.parallel import DistributedDataParallel

        trainer = DistributedDataParallel(
            trainer, device_ids=[device.index] if device.type == "cuda" else None,
            static_graph=True)  # the same parameters every step (some, e.g. the DKRL
            # operator of a cluster absent from a minibatch, may take no gradient)
    generator = torch.Generator().manual_seed(cfg.seed + 1000 * attempt)
    buffer = dataset.replay_buffer(horizon + 1, cfg.batch_size, generator=generator,
                                   traj_ids=traj_ids, weighting=cfg.replay_weighting)
    transitions = len(buffer.storage)
    per_epoch = cfg.minibatches_per_epoch or max(1, math.ceil(
        transitions / (cfg.batch_size * horizon)))
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=epochs * per_epoch)
    result = TrainResult(model=model, epochs=epochs)
    reference, before = None, 0.0  # the first epoch's mean loss; seconds of earlier sittings
    if saved is not None:
        had = saved["fingerprint"]["transitions"]
        if had != transitions:
            raise TkoopConfigError(
                f"{checkpoint} holds a partial training run on {had} transitions, this "
                f"dataset has {transitions}; delete it to train from scratch")
        shapes = {k: tuple(v.shape) for k, v in saved["loss_module"].items()}
        if shapes != {k: tuple(v.shape) for k, v in loss_module.state_dict().items()}:
            raise TkoopConfigError(
                f"{checkpoint} holds a partial training run of another model or loss (other "
                f"parameter names or shapes, e.g. another latent dimension or method); delete "
                f"it to train this one from scratch")
        loss_module.load_state_dict(saved["loss_module"])
        optimizer.load_state_dict(saved["optimizer"])
        scheduler.load_state_dict(saved["scheduler"])
        generator.set_state(saved["generator"])
        torch.set_rng_state(saved["torch_rng"])
        result.history, reference, before = list(saved["history"]), saved["reference"], \
            saved["seconds"]
    start = time.perf_counter()
    bar = tqdm(range(len(result.history), epochs), desc=prefix or "train", unit="epoch",
               disable=not progress, initial=len(result.history), total=epochs)
    for epoch in bar:
        sums: dict[str, float] = {}
        for _ in range(per_epoch):
            batch = buffer.sample()  # the global minibatch, the same on every rank
            if world > 1:
                batch = batch[rank::world]
            total, outputs, keys = trainer(batch.to(device))
            means = _mean_over_ranks(torch.cat([total.detach()[None], outputs.detach()]), world)
            value = float(means[0])
            if not math.isfinite(value):
                raise TrainingCollapsed(f"loss {value} at epoch {epoch + 1}")
            if reference is not None and value > cfg.explode_factor * reference:
                raise TrainingCollapsed(f"loss {value:.3g} > {cfg.explode_factor:g} x the first "
                                        f"epoch's {reference:.3g} at epoch {epoch + 1}")
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            optimizer.step()
            scheduler.step()
            for key, val in zip(keys, means[1:].tolist()):
                sums[key] = sums.get(key, 0.0) + val
            sums["loss"] = sums.get("loss", 0.0) + value
        row = {k: v / per_epoch for k, v in sums.items()}
        row.update(epoch=epoch + 1, lr=scheduler.get_last_lr()[0])
        if reference is None:
            reference = row["loss"]
        result.history.append(row)
        if checkpoint is not None and rank == 0:
            _save_partial(checkpoint, cfg, horizon, transitions, attempt, epochs, collapses,
                          loss_module, optimizer, scheduler, generator, result, reference,
                          before + time.perf_counter() - start)
            fault_point("epoch", epoch + 1)
        bar.set_postfix(loss=f"{row['loss']:.4g}")
        if logger is not None:
            logger.log_metrics({f"{prefix}/{k}": v for k, v in row.items()}, step=epoch + 1)
    result.seconds = before + time.perf_counter() - start
    return result
