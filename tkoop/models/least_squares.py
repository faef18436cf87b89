"""Least-squares linear operators on a learned lift (EDMD with control, Williams et al. 2015;
Korda and Mezic 2018): a diagnostic of how well a trained (A, B) fits its own lift.

For transitions (x_t, u_t, x_{t+1}) and the model's lift z = g(x_bar):

.. math::

    [A\\;B] = \\arg\\min_{A, B} \\sum_t \\| g(\\bar x_{t+1}) - A g(\\bar x_t) - B u_t \\|^2
              + \\lambda \\,\\overline{\\operatorname{diag} G}\\, \\|[A\\;B]\\|_F^2,
    \\qquad G = \\sum_t [z_t; u_t][z_t; u_t]^\\top

solved by the normal equations in float64 (one output row at a time is the same problem, so
each state dimension's one-step prediction is the best any (A, B) gives on this lift). The
lift stays as trained. Not part of the paper's method, which trains (A, B) with the lift by
Eq. 6; the diagnosis recipe's ``refit`` rows use it.
"""

from __future__ import annotations

import copy

import torch

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.models.koopman import KoopmanModel


def sample_transitions(dataset, ids: torch.Tensor, count: int, seed: int = 0,
                       chunk: int = 64) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(x_t, u_t, x_{t+1}) of whole trajectories ``ids`` of ``dataset`` (a
    :class:`tkoop.data.TrajectoryDataset`) in a seeded order, until at least ``count``
    transitions; pairs never cross a trajectory's end."""
    order = ids[torch.randperm(len(ids), generator=torch.Generator().manual_seed(seed))]
    x0, u0, x1, total = [], [], [], 0
    for start in range(0, len(order), chunk):  # read only the trajectories needed
        for traj in dataset.trajectories(order[start:start + chunk]):
            x, u = traj["state"], traj["action"]
            x0.append(x[:-1])
            u0.append(u[:-1])
            x1.append(x[1:])
            total += x.shape[0] - 1
            if total >= count:
                return torch.cat(x0), torch.cat(u0), torch.cat(x1)
    if total == 0:
        raise TkoopDataError("no transitions: the trajectories are empty or ids is empty")
    return torch.cat(x0), torch.cat(u0), torch.cat(x1)


def ridge_regression(features: torch.Tensor, target: torch.Tensor, ridge: float = 1e-6
                     ) -> torch.Tensor:
    """W (out, in) minimising ||target - features W^T||^2 + ridge mean(diag G) ||W||^2,
    G = features^T features (float64)."""
    features, target = features.double(), target.double()
    gram = features.T @ features
    gram += ridge * gram.diagonal().mean() * torch.eye(gram.shape[0], dtype=gram.dtype,
                                                       device=gram.device)
    return torch.linalg.solve(gram, features.T @ target).T


@torch.no_grad()
def refit_linear_operators(model: KoopmanModel, states: torch.Tensor, actions: torch.Tensor,
                           next_states: torch.Tensor, ridge: float = 1e-6) -> KoopmanModel:
    """A copy of ``model`` whose (A, B) are the least-squares fit on its own lift of the
    transitions ``states`` (T, n') --``actions`` (T, m)--> ``next_states`` (T, n'),
    physical units.

    >>> import torch
    >>> torch.manual_seed(0) and None
    >>> model = KoopmanModel(state_dim=2, action_dim=1, latent_dim=4, hidden=8, blocks=1)
    >>> x, u = torch.randn(500, 2), torch.randn(500, 1)
    >>> A, B = torch.randn(4, 4) * 0.3, torch.randn(4, 1)
    >>> # next states with x_bar+ = (A z + B u)[:2]: the refit's state rows recover A, B
    >>> with torch.no_grad():
    ...     x_next = model.normalizer.denormalize((model.encode(x) @ A.T + u @ B.T)[:, :2])
    >>> fit = refit_linear_operators(model, x, u, x_next, ridge=0.0)
    >>> bool(torch.allclose(fit.A.weight[:2], A[:2], atol=1e-4))
    True
    """
    if type(model).step is not KoopmanModel.step:
        raise TkoopConfigError(f"{type(model).__name__} does not step as z+ = A z + B u; the "
                               f"least-squares refit applies to KoopmanModel (Ours, DKUC)")
    if not (states.shape[0] == actions.shape[0] == next_states.shape[0]) or \
            states.shape[-1] != model.state_dim or actions.shape[-1] != model.action_dim:
        raise TkoopDataError(f"transitions of shapes {tuple(states.shape)}, "
                             f"{tuple(actions.shape)}, {tuple(next_states.shape)} do not fit "
                             f"the model's (T, {model.state_dim}), (T, {model.action_dim})")
    device = model.A.weight.device
    z = model.encode(states.to(device, torch.float32))
    z_next = model.encode(next_states.to(device, torch.float32))
    weights = ridge_regression(torch.cat([z, actions.to(device)], -1), z_next, ridge)  # [A B]
    fitted = copy.deepcopy(model)
    n = model.latent_dim
    fitted.A.weight.copy_(weights[:, :n])
    fitted.B.weight.copy_(weights[:, n:])
    return fitted.eval()
