"""NNDM (Nagabandi et al. 2017): a network that predicts the state change.

.. math::

    \\bar x_{t+1} = \\bar x_t + \\mu_\\Delta + \\sigma_\\Delta \\odot
    f_\\theta\\big([\\bar x_t, (u_t - \\mu_u) / \\sigma_u]\\big)

Inputs are normalised state and action, the output is the normalised state change,
each with its own statistics (``anagabandi/nn_dynamics`` main.py: mean_x/std_x, mean_y/std_y,
mean_z/std_z; verified). Our reading: the residual network of Table 5 (hidden 256 for
Flat-Go2, 512 on the suites Table 5 lists) in place of the original one-hidden-layer MLP.
"""

from __future__ import annotations

import torch
from torch import nn

from tkoop.models.encoder import ResidualNetwork
from tkoop.models.koopman import StateNormalizer


class DeltaDynamicsModel(nn.Module):
    in_keys = ["state", "action"]
    out_keys = ["next_state_pred"]

    def __init__(self, state_dim: int, action_dim: int, *, hidden: int = 256, blocks: int = 3,
                 state_mean: torch.Tensor | None = None, state_std: torch.Tensor | None = None,
                 action_mean: torch.Tensor | None = None, action_std: torch.Tensor | None = None,
                 delta_mean: torch.Tensor | None = None, delta_std: torch.Tensor | None = None,
                 ) -> None:
        super().__init__()
        self.state_dim, self.action_dim, self.hidden, self.blocks = (state_dim, action_dim,
                                                                     hidden, blocks)

        def stats(mean, std, dim):
            return StateNormalizer(torch.zeros(dim) if mean is None else torch.as_tensor(mean),
                                   torch.ones(dim) if std is None else torch.as_tensor(std))

        self.normalizer = stats(state_mean, state_std, state_dim)
        self.action_normalizer = stats(action_mean, action_std, action_dim)
        self.delta_normalizer = stats(delta_mean, delta_std, state_dim)
        self.net = ResidualNetwork(state_dim + action_dim, state_dim, hidden, blocks)

    def delta_normalized(self, x_bar: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """f_theta: normalised state change (the training target)."""
        return self.net(torch.cat([x_bar, self.action_normalizer.normalize(u)], -1))

    def step_normalized(self, x_bar: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        delta = self.delta_normalizer.denormalize(self.delta_normalized(x_bar, u))
        return x_bar + delta

    def rollout_normalized(self, x0_bar: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, n'), (B, H, m) -> normalised x_1..x_H, (B, H, n')."""
        x, out = x0_bar, []
        for h in range(actions.shape[1]):
            x = self.step_normalized(x, actions[:, h])
            out.append(x)
        return torch.stack(out, 1)

    def predict_states(self, x0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x_bar = self.rollout_normalized(self.normalizer.normalize(x0), actions)
        return self.normalizer.denormalize(x_bar)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.predict_states(state, action.unsqueeze(-2)).squeeze(-2)

    def config(self) -> dict:
        return {"state_dim": self.state_dim, "action_dim": self.action_dim,
                "hidden": self.hidden, "blocks": self.blocks}
