"""A diagonal-covariance Gaussian mixture fitted by EM (the clusters of DKRL's local operators).

.. math::

    p(x) = \\sum_k \\pi_k \\, \\mathcal N(x; \\mu_k, \\mathrm{diag}(\\sigma_k^2)), \\qquad
    c(x) = \\arg\\max_k \\; \\log \\pi_k + \\log \\mathcal N(x; \\mu_k, \\sigma_k^2)
"""

from __future__ import annotations

import math

import torch
from torch import nn

from tkoop.errors import TkoopDataError


class DiagonalGMM(nn.Module):
    def __init__(self, num_components: int, dim: int, min_var: float = 1e-4) -> None:
        super().__init__()
        self.register_buffer("log_weights",
                             torch.full((num_components,), -math.log(num_components)))
        self.register_buffer("means", torch.zeros(num_components, dim))
        self.register_buffer("vars", torch.ones(num_components, dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.min_var = min_var

    def log_joint(self, x: torch.Tensor) -> torch.Tensor:
        """(N, K): log pi_k + log N(x; mu_k, sigma_k^2)."""
        diff = x.unsqueeze(1) - self.means
        log_norm = -0.5 * (diff.square() / self.vars + self.vars.log() + math.log(2 * math.pi))
        return self.log_weights + log_norm.sum(-1)

    @torch.no_grad()
    def fit(self, x: torch.Tensor, iterations: int = 100, seed: int = 0, tol: float = 1e-6
            ) -> float:
        """EM from means drawn as distinct data points; returns the final mean log-likelihood."""
        x = x.reshape(-1, x.shape[-1]).to(self.means.dtype)
        k = self.means.shape[0]
        if x.shape[0] < k:
            raise TkoopDataError(f"{x.shape[0]} points cannot fit {k} mixture components")
        generator = torch.Generator().manual_seed(seed)
        self.means.copy_(x[torch.randperm(x.shape[0], generator=generator)[:k]])
        self.vars.copy_(x.var(0, unbiased=False).clamp_min(self.min_var).expand_as(self.vars))
        self.log_weights.fill_(-math.log(k))
        previous = -math.inf
        for _ in range(iterations):
            joint = self.log_joint(x)  # E step
            total = torch.logsumexp(joint, 1, keepdim=True)
            resp = (joint - total).exp()
            mass = resp.sum(0) + 1e-10  # M step
            self.log_weights.copy_((mass / x.shape[0]).log())
            self.means.copy_(resp.T @ x / mass[:, None])
            second = resp.T @ x.square() / mass[:, None]
            self.vars.copy_((second - self.means.square()).clamp_min(self.min_var))
            likelihood = float(total.mean())
            if likelihood - previous < tol:
                break
            previous = likelihood
        self.fitted.fill_(True)
        return likelihood

    def assign(self, x: torch.Tensor) -> torch.Tensor:
        """Hard cluster index of each row: (N,) long."""
        if not bool(self.fitted):
            raise TkoopDataError("the mixture is not fitted: call fit(states) first")
        return self.log_joint(x).argmax(-1)
