"""Sampling-based MPC for NNDM (Nagabandi et al. 2017), batched over robots.

Per robot, K input sequences U^(k) in [u_min, u_max]^{H x m} are rolled through the learned
model and scored with the same tracking cost as the linear MPC (normalised states):

.. math::

    J(U) = \\sum_{h=1}^{H-1} \\|\\bar x_h - \\bar x^*_h\\|_Q^2 + \\|\\bar x_H - \\bar x^*_H\\|_F^2
    + \\sum_{h=0}^{H-1} \\|u_h\\|_R^2

The first iteration samples uniformly within the bounds (Nagabandi's random shooting);
``iterations > 1`` refines by the cross-entropy method (Gaussian refit on the ``elites``
best, clipped to the bounds). The first input of the best sequence is applied and the best
sequence, shifted, seeds the next step's Gaussian. Departure: the original random shooting
used 1000-15000 candidates for a single robot; the CPU configuration uses far fewer.
"""

from __future__ import annotations

import torch
from torch import nn

from tkoop.control.mpc import module_device
from tkoop.errors import TkoopDataError


class SamplingMPCPolicy(nn.Module):
    in_keys = ["state", "reference"]
    out_keys = ["action"]

    def __init__(self, model: nn.Module, horizon: int, u_min: torch.Tensor, u_max: torch.Tensor,
                 *, num_candidates: int = 256, iterations: int = 1, elites: int = 16,
                 Q: float = 1.0, R: float = 1e-3, F: float | None = None, seed: int = 0) -> None:
        super().__init__()
        self.model = model.eval()
        self.horizon, self.k, self.iterations, self.elites = horizon, num_candidates, \
            iterations, min(elites, num_candidates)
        # rollouts on the model's device; candidates drawn on the CPU generator and moved,
        # so a seed gives the same candidates on every device
        self.device = module_device(model)
        self.u_min = torch.as_tensor(u_min, dtype=torch.float32, device=self.device)
        self.u_max = torch.as_tensor(u_max, dtype=torch.float32, device=self.device)
        self.q, self.r, self.f = Q, R, Q if F is None else F
        self.generator = torch.Generator(device="cpu").manual_seed(seed)
        self._mean: torch.Tensor | None = None

    def reset(self) -> None:
        self._mean = None

    def qp_counts(self) -> None:
        """No QP: random shooting."""
        return None

    def cost(self, x_bar: torch.Tensor, ref_bar: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
        """(N, K, H, n'), (N, 1, H, n'), (N, K, H, m) -> (N, K)."""
        err = (x_bar - ref_bar).square().sum(-1)  # (N, K, H)
        return (self.q * err[..., :-1].sum(-1) + self.f * err[..., -1]
                + self.r * U.square().sum((-1, -2)))

    @torch.no_grad()
    def forward(self, state: torch.Tensor, reference: torch.Tensor,
                u_min: torch.Tensor | None = None, u_max: torch.Tensor | None = None
                ) -> torch.Tensor:
        """``u_min``/``u_max`` (N, m): per-robot boxes, intersected with the policy's own."""
        if not torch.isfinite(state).all():
            raise TkoopDataError("the state holds NaN or inf: no action from a broken state")
        n, m, h, k = state.shape[0], self.u_min.shape[0], self.horizon, self.k
        out_device, dev = state.device, self.device
        state, reference = state.to(dev), reference.to(dev)
        norm = self.model.normalizer
        x0_bar = norm.normalize(state)
        ref_bar = norm.normalize(reference[:, :h]).unsqueeze(1)
        lo, hi = self.u_min.expand(n, m), self.u_max.expand(n, m)
        if u_min is not None:
            lo = torch.maximum(lo, u_min.to(dev, lo.dtype))
            hi = torch.minimum(hi, u_max.to(dev, hi.dtype)).maximum(lo)
        lo4, hi4 = lo[:, None, None], hi[:, None, None]  # (N, 1, 1, m)
        span = hi4 - lo4
        best_U, best_cost = None, None
        mean = self._mean if (self._mean is not None and self._mean.shape[0] == n) else None
        std = (0.25 * span[:, 0]).expand(n, h, m)
        for iteration in range(self.iterations):
            if iteration == 0 and mean is None:
                U = lo4 + span * torch.rand(n, k, h, m, generator=self.generator,
                                              device="cpu").to(dev)
            else:
                noise = torch.randn(n, k, h, m, generator=self.generator, device="cpu").to(dev)
                U = torch.maximum(torch.minimum(mean.unsqueeze(1) + std.unsqueeze(1) * noise,
                                                hi4), lo4)
            x_bar = self.model.rollout_normalized(
                x0_bar.repeat_interleave(k, 0), U.reshape(n * k, h, m)).reshape(n, k, h, -1)
            cost = self.cost(x_bar, ref_bar, U)
            order = cost.argsort(-1)[:, :self.elites]
            elite = torch.take_along_dim(U, order[..., None, None], dim=1)
            mean, std = elite.mean(1), elite.std(1).clamp_min(1e-3)
            top = cost.gather(1, order[:, :1]).squeeze(1)
            candidate = elite[:, 0]
            if best_U is None:
                best_U, best_cost = candidate, top
            else:
                better = top < best_cost
                best_U = torch.where(better[:, None, None], candidate, best_U)
                best_cost = torch.minimum(top, best_cost)
        self._mean = torch.cat([best_U[:, 1:], best_U[:, -1:]], 1)
        return best_U[:, 0].to(out_device, state.dtype)
