"""The five methods of the paper as (model, loss) builders, one name each.

=============  ==================================  =========================================
name           model                               loss
=============  ==================================  =========================================
incremental    KoopmanModel (Eq. 3-4)              KoopmanKStepLoss (Eq. 6)
dkuc           KoopmanModel (same structure)       ShiMengKStepLoss
dkac           ControlAffineKoopmanModel           ShiMengKStepLoss(normalize_main=False)
dkrl           LocalKoopmanModel (GMM, K = 5)      KoopmanKStepLoss (our reading)
nndm           DeltaDynamicsModel                  DeltaMSELoss (one step)
=============  ==================================  =========================================

:data:`METHOD_SPECS` is the one registry of the methods: model builder, loss and the
controller that tracks with the model (the linear MPC of Eq. 5, or sampling MPC for NNDM).

Common parameters follow Table 5 (n = 384 for Go2, hidden 256, 3 blocks, gamma 0.99,
alpha 0.1); ``latent_dim`` is ignored by NNDM, which has no latent space.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn
from torchrl.objectives import LossModule

from tkoop.data import TrajectoryDataset
from tkoop.data.dataset import STD_FLOOR, floored_std
from tkoop.errors import TkoopConfigError
from tkoop.models import (
    ControlAffineKoopmanModel,
    DeltaDynamicsModel,
    KoopmanModel,
    LocalKoopmanModel,
)
from tkoop.objectives import DeltaMSELoss, KoopmanKStepLoss, ShiMengKStepLoss
from tkoop.options import METHODS


@dataclass
class MethodConfig:
    latent_dim: int = 384  # n^(0), Table 5 (Flat-Go2)
    hidden: int = 256
    blocks: int = 3
    nndm_hidden: int = 256  # Table 5: 256 on Flat-Go2 (512 on Flat-ANYmal-D, Rough-Go2/G1)
    gamma: float = 0.99
    alpha: float = 0.1
    dkrl_clusters: int = 5
    loss_variant: str = "paper"  # or "released" (the authors' train.py)
    # the least state std the normaliser divides by (data units): tkoop.data.STD_FLOOR, or
    # the reference noise's std for the humanoids (recipes/reproduce/config/flat-g1.yaml)
    state_std_floor: float = STD_FLOOR


def dataset_statistics(dataset: TrajectoryDataset, traj_ids: torch.Tensor | None = None,
                       state_std_floor: float = STD_FLOOR) -> dict[str, torch.Tensor]:
    """Mean / std of states (the std at least ``state_std_floor``), actions and normalised
    one-step state changes."""
    rows = dataset.rows
    if traj_ids is not None:
        rows = rows[torch.isin(rows.get("traj_id"), torch.as_tensor(traj_ids))]
    x, u, traj = rows.get("state").double(), rows.get("action").double(), rows.get("traj_id")
    mean, std = x.mean(0), floored_std(x, state_std_floor)
    same = traj[1:] == traj[:-1]
    delta = ((x[1:] - x[:-1]) / std)[same]
    return {"state_mean": mean.float(), "state_std": std.float(),
            "action_mean": u.mean(0).float(), "action_std": floored_std(u).float(),
            "delta_mean": delta.mean(0).float(), "delta_std": floored_std(delta).float(),
            "states": x.float()}


def _koopman(cls):
    def build(state_dim, action_dim, n, cfg, stats, common, seed):
        return cls(state_dim, action_dim, n, **common)
    return build


def _local_koopman(state_dim, action_dim, n, cfg, stats, common, seed):
    model = LocalKoopmanModel(state_dim, action_dim, n, num_clusters=cfg.dkrl_clusters, **common)
    model.gmm.fit(model.normalizer.normalize(stats["states"]), seed=seed)
    return model


def _delta(state_dim, action_dim, n, cfg, stats, common, seed):
    return DeltaDynamicsModel(state_dim, action_dim, hidden=cfg.nndm_hidden, blocks=cfg.blocks,
                              **{k: stats[k] for k in ("state_mean", "state_std", "action_mean",
                                                       "action_std", "delta_mean",
                                                       "delta_std")})


@dataclass(frozen=True)
class MethodSpec:
    """One method: how to build its model and its loss, and which controller tracks with it
    (``"linear"``: the condensed QP of Eq. 5; ``"sampling"``: random shooting / CEM)."""

    model: Callable[..., nn.Module]  # (n', m, n, cfg, stats, common kwargs, seed)
    loss: Callable[[nn.Module, MethodConfig], LossModule]
    controller: str


METHOD_SPECS: dict[str, MethodSpec] = {
    "incremental": MethodSpec(_koopman(KoopmanModel), lambda model, c: KoopmanKStepLoss(
        model, gamma=c.gamma, alpha=c.alpha, variant=c.loss_variant), "linear"),
    "dkrl": MethodSpec(_local_koopman, lambda model, c: KoopmanKStepLoss(
        model, gamma=c.gamma, alpha=c.alpha, variant=c.loss_variant), "linear"),
    "dkuc": MethodSpec(_koopman(KoopmanModel), lambda model, c: ShiMengKStepLoss(
        model, gamma=c.gamma), "linear"),
    "dkac": MethodSpec(_koopman(ControlAffineKoopmanModel), lambda model, c: ShiMengKStepLoss(
        model, gamma=c.gamma, normalize_main=False), "linear"),
    "nndm": MethodSpec(_delta, lambda model, c: DeltaMSELoss(model), "sampling"),
}
assert tuple(METHOD_SPECS) == ("incremental", "dkrl", "dkuc", "dkac", "nndm")


def method_spec(method: str) -> MethodSpec:
    if method not in METHOD_SPECS:
        raise TkoopConfigError(f"unknown method {method!r}; choose one of {METHODS}")
    return METHOD_SPECS[method]


def build_model(method: str, state_dim: int, action_dim: int, cfg: MethodConfig,
                stats: dict[str, torch.Tensor], latent_dim: int | None = None,
                seed: int = 0) -> nn.Module:
    """A freshly initialised model of ``method`` normalised with ``stats``."""
    spec = method_spec(method)
    common = dict(state_mean=stats["state_mean"], state_std=stats["state_std"],
                  hidden=cfg.hidden, blocks=cfg.blocks)
    return spec.model(state_dim, action_dim, latent_dim or cfg.latent_dim, cfg, stats, common,
                      seed)


def build_loss(method: str, model: nn.Module, cfg: MethodConfig) -> LossModule:
    return method_spec(method).loss(model, cfg)


_CLASSES = {"KoopmanModel": KoopmanModel, "ControlAffineKoopmanModel": ControlAffineKoopmanModel,
            "LocalKoopmanModel": LocalKoopmanModel, "DeltaDynamicsModel": DeltaDynamicsModel}


def model_payload(method: str, model: nn.Module, **extra) -> dict:
    """What :func:`load_model` needs to rebuild ``model`` (for save_checkpoint)."""
    init = model.config()
    if isinstance(model, LocalKoopmanModel):
        init["num_clusters"] = model.num_clusters
    return {"method": method, "class": type(model).__name__, "init": init,
            "state_dict": model.state_dict(), **extra}


def load_model(payload: dict) -> nn.Module:
    """The model saved by :func:`model_payload`."""
    cls = _CLASSES.get(payload.get("class"))
    if cls is None:
        raise TkoopConfigError(f"unknown model class {payload.get('class')!r}")
    model = cls(**payload["init"])
    if isinstance(model, LocalKoopmanModel):
        model.gmm.fitted.fill_(True)
    model.load_state_dict(payload["state_dict"])
    return model
