"""k-step losses of the Koopman models and of the baselines, as TorchRL ``LossModule`` s.

Every loss reads slices ``td`` of shape [B, H + 1] (``"state"`` x_t..x_{t+H} in physical
units, ``"action"`` u_t..u_{t+H}; the last action is unused) and returns a TensorDict whose
``loss_*`` entries add up to the training objective, plus unweighted metrics.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.models.koopman import KoopmanModel
from tkoop.models.nndm import DeltaDynamicsModel


def _slices(td: TensorDictBase, state_key: NestedKey, action_key: NestedKey,
            state_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    x, u = td.get(state_key), td.get(action_key)
    if x.ndim != 3 or x.shape[-1] != state_dim or u.shape[:2] != x.shape[:2]:
        raise TkoopDataError(f"expected slices [B, H+1, {state_dim}] of states and [B, H+1, m] "
                             f"of actions, got {tuple(x.shape)} and {tuple(u.shape)}")
    if x.shape[1] < 2:
        raise TkoopDataError("a slice needs at least two states (H >= 1)")
    return x, u


class _SliceLoss(LossModule):
    @dataclass
    class _AcceptedKeys:
        """Keys read from the slices: ``state`` [B, H+1, n'] and ``action`` [B, H+1, m]."""

        state: NestedKey = "state"
        action: NestedKey = "action"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass


class KoopmanKStepLoss(_SliceLoss):
    """Eq. 6, the discounted k-step loss of the incremental method.

    .. math::

        \\mathcal L = \\frac1H \\sum_{h=1}^{H} \\gamma^h \\Big(
        \\underbrace{\\|\\hat z_{t+h} - g(\\bar x_{t+h})\\|_2^2}_{L_{linear}}
        + \\alpha \\underbrace{\\|P \\hat z_{t+h} - \\bar x_{t+h}\\|_2^2}_{L_{recon}} \\Big),
        \\quad \\hat z_t = g(\\bar x_t), \\; \\hat z_{t+h} = A \\hat z_{t+h-1} + B u_{t+h-1}

    averaged over the batch; gamma = 0.99, alpha = 0.1, H = 16 (24 for H1) in Table 5.
    Returns ``loss_linear`` (= L_linear) and ``loss_recon`` (= alpha L_recon), whose sum is
    the objective, and ``L_linear``, ``L_recon`` unweighted.

    ``variant="released"`` reproduces the authors' train.py instead: per-step MSE (mean
    over batch and latent dims), weights gamma^h normalised by their sum, and an alpha term
    that compares P z_hat_{t+h} with the *previous prediction* P z_hat_{t+h-1}
    (docs/references.md, "Training data and loss").
    """

    def __init__(self, model: KoopmanModel, *, gamma: float = 0.99, alpha: float = 0.1,
                 variant: str = "paper") -> None:
        super().__init__()
        if variant not in ("paper", "released"):
            raise TkoopConfigError(f"variant must be 'paper' or 'released', got {variant!r}")
        self.model, self.gamma, self.alpha, self.variant = model, gamma, alpha, variant

    def forward(self, td: TensorDictBase) -> TensorDict:
        m = self.model
        x, u = _slices(td, self.tensor_keys.state, self.tensor_keys.action, m.state_dim)
        horizon = x.shape[1] - 1
        x_bar = m.normalizer.normalize(x)
        z_true = m.encode_normalized(x_bar)  # g(x_bar_{t..t+H}): (B, H+1, n)
        z_hat = m.rollout(z_true[:, 0], u[:, :horizon], x_bar[:, 0])  # (B, H, n)
        weights = self.gamma ** torch.arange(1, horizon + 1, dtype=x.dtype, device=x.device)
        if self.variant == "paper":
            linear = (z_hat - z_true[:, 1:]).square().sum(-1).mean(0)  # (H,)
            recon = (m.decode(z_hat) - x_bar[:, 1:]).square().sum(-1).mean(0)
            l_linear = (weights * linear).sum() / horizon
            l_recon = (weights * recon).sum() / horizon
        else:
            previous = torch.cat([z_true[:, :1], z_hat[:, :-1]], 1)
            linear = (z_hat - z_true[:, 1:]).square().mean((0, 2))
            recon = (m.decode(z_hat) - m.decode(previous)).square().mean((0, 2))
            l_linear = (weights * linear).sum() / weights.sum()
            l_recon = (weights * recon).sum() / weights.sum()
        return TensorDict(loss_linear=l_linear, loss_recon=self.alpha * l_recon,
                          L_linear=l_linear.detach(), L_recon=l_recon.detach(), batch_size=[])


class ShiMengKStepLoss(_SliceLoss):
    """DKUC / DKAC loss (Shi and Meng 2022, ``Klinear_loss`` with ``all_loss=1``; verified).

    .. math::

        L = \\frac{\\sum_{i=0}^{K-1} \\gamma^i \\mathrm{MSE}(\\hat z_{i+1}, g(x_{i+1}))}
                 {\\sum_i \\gamma^i}
        + 0.5 \\, \\frac{\\sum_{i=0}^{K-1} \\mathrm{MSE}(g(P \\hat z_{i+1}), \\hat z_{i+1})}
                        {\\sum_i \\gamma^i}

    MSE is the mean over batch and latent dims. ``normalize_main=False`` keeps the DKAC
    script's quirk of not dividing the first term by sum gamma^i. ``gamma``: Table 5 of
    the paper gives 0.99 for every method (Shi and Meng's own default is 0.8).
    """

    def __init__(self, model: KoopmanModel, *, gamma: float = 0.99, aug_weight: float = 0.5,
                 normalize_main: bool = True) -> None:
        super().__init__()
        self.model, self.gamma, self.aug_weight = model, gamma, aug_weight
        self.normalize_main = normalize_main

    def forward(self, td: TensorDictBase) -> TensorDict:
        m = self.model
        x, u = _slices(td, self.tensor_keys.state, self.tensor_keys.action, m.state_dim)
        horizon = x.shape[1] - 1
        x_bar = m.normalizer.normalize(x)
        z_true = m.encode_normalized(x_bar)
        z_hat = m.rollout(z_true[:, 0], u[:, :horizon], x_bar[:, 0])
        weights = self.gamma ** torch.arange(horizon, dtype=x.dtype, device=x.device)
        main = (weights * (z_hat - z_true[:, 1:]).square().mean((0, 2))).sum()
        if self.normalize_main:
            main = main / weights.sum()
        reencoded = m.encode_normalized(m.decode(z_hat))
        aug = (reencoded - z_hat).square().mean((0, 2)).sum() / weights.sum()
        return TensorDict(loss_kstep=main, loss_reencode=self.aug_weight * aug,
                          kstep=main.detach(), reencode=aug.detach(), batch_size=[])


class DeltaMSELoss(_SliceLoss):
    """NNDM: one-step MSE on the normalised state change (Nagabandi et al. 2017), over every
    consecutive pair of the slice: mean over pairs and dims of
    (f(x_bar_t, u_t) - (Delta x_bar_t - mu_Delta) / sigma_Delta)^2."""

    def __init__(self, model: DeltaDynamicsModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, td: TensorDictBase) -> TensorDict:
        m = self.model
        x, u = _slices(td, self.tensor_keys.state, self.tensor_keys.action, m.state_dim)
        x_bar = m.normalizer.normalize(x)
        target = m.delta_normalizer.normalize(x_bar[:, 1:] - x_bar[:, :-1])
        pred = m.delta_normalized(x_bar[:, :-1], u[:, :-1])
        loss = (pred - target).square().mean()
        return TensorDict(loss_delta=loss, delta_mse=loss.detach(), batch_size=[])
