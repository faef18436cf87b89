"""Eq. 5 condensed over the inputs: a box-constrained QP whose Hessian depends only on the model.

With z_{k+1} = A z_k + B u_k and P = [I_{n'} 0] the predicted states are

.. math::

    \\hat X = [P z_1; \\dots; P z_H] = M z_t + C U, \\qquad
    M = \\begin{bmatrix} P A \\\\ \\vdots \\\\ P A^H \\end{bmatrix}, \\quad
    C_{k j} = P A^{k-1-j} B \\; (j < k)

and Eq. 5, :math:`\\sum_{k=1}^{H-1} \\|\\hat x_k - x^*_k\\|_Q^2 + \\|\\hat x_H - x^*_H\\|_F^2 +
\\sum_{j=0}^{H-1} \\|u_j\\|_R^2`, with the optional action-smoothing term
:math:`\\sum_{j=0}^{H-1} \\|u_j - u_{j-1}\\|_S^2` (u_{-1}: the action applied last; not in the
paper, S = 0 by default), i.e. :math:`\\|D U - E u_{-1}\\|^2_{\\bar S}` with D the block
first-difference matrix and E u_{-1} = (u_{-1}, 0, ..., 0), becomes

.. math::

    \\min_{u_{min} \\le U \\le u_{max}} \\tfrac12 U^\\top \\mathcal H U + q^\\top U, \\qquad
    \\mathcal H = 2 (C^\\top \\bar Q C + \\bar R + D^\\top \\bar S D), \\quad
    q = 2 C^\\top \\bar Q (M z_t - X^*) - 2 D^\\top \\bar S E u_{-1}

with :math:`\\bar Q = \\mathrm{blkdiag}(Q, \\dots, Q, F)`,
:math:`\\bar R = \\mathrm{blkdiag}(R, \\dots, R)`,
:math:`\\bar S` likewise. Only q changes from one control step to the next; it is affine in
z_t, X* and u_{-1}.
Shapes: A (n, n), B (n, m), U = vec(u_0..u_{H-1}) (H m), X* = vec(x*_1..x*_H) (H n').
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tkoop.errors import TkoopConfigError


def _as_matrix(weight: torch.Tensor, dim: int, name: str, device: torch.device
               ) -> torch.Tensor:
    weight = torch.as_tensor(weight, device=device)
    if weight.ndim == 0:
        return weight * torch.eye(dim, dtype=weight.dtype, device=device)
    if weight.ndim == 1:
        if weight.shape[0] != dim:
            raise TkoopConfigError(f"{name} has {weight.shape[0]} weights, expected {dim}")
        return torch.diag(weight)
    if weight.shape != (dim, dim):
        raise TkoopConfigError(f"{name} must be ({dim}, {dim}), got {tuple(weight.shape)}")
    return weight


@dataclass
class CondensedMPC:
    """The condensed problem of one model; build with :func:`condense`."""

    M: torch.Tensor  # (H n', n)
    C: torch.Tensor  # (H n', H m)
    Q_bar: torch.Tensor  # (H n', H n')
    R_bar: torch.Tensor  # (H m, H m)
    hessian: torch.Tensor  # (H m, H m)
    D: torch.Tensor  # (H m, H m) first differences: (D U)_j = u_j - u_{j-1}, u_{-1} = 0
    S_bar: torch.Tensor  # (H m, H m) smoothing weights blkdiag(S, ..., S)
    horizon: int
    state_dim: int
    action_dim: int

    @property
    def smoothing(self) -> bool:
        return bool(self.S_bar.abs().max() > 0)

    def _first_block(self, u_prev: torch.Tensor) -> torch.Tensor:
        """E u_prev = (u_prev, 0, ..., 0): (B, m) -> (B, H m)."""
        return torch.nn.functional.pad(u_prev, (0, (self.horizon - 1) * self.action_dim))

    def linear_term(self, z0: torch.Tensor, x_ref: torch.Tensor,
                    u_prev: torch.Tensor | None = None) -> torch.Tensor:
        """q = 2 C^T Q_bar (M z0 - X*) - 2 D^T S_bar E u_prev: z0 (B, n), x_ref (B, H, n'),
        u_prev (B, m) -> (B, H m). ``u_prev`` is required when S != 0."""
        residual = z0 @ self.M.T - x_ref.reshape(x_ref.shape[0], -1)
        q = 2.0 * (residual @ self.Q_bar) @ self.C
        if self.smoothing:
            if u_prev is None:
                raise TkoopConfigError("the smoothing term needs u_prev, the last applied action")
            q = q - 2.0 * (self._first_block(u_prev.to(q.dtype)) @ self.S_bar) @ self.D
        return q

    def cost(self, U: torch.Tensor, z0: torch.Tensor, x_ref: torch.Tensor,
             u_prev: torch.Tensor | None = None) -> torch.Tensor:
        """Eq. 5 (plus the smoothing term) evaluated directly, not through the QP: (B,)."""
        err = z0 @ self.M.T + U @ self.C.T - x_ref.reshape(x_ref.shape[0], -1)
        out = (err @ self.Q_bar * err).sum(-1) + (U @ self.R_bar * U).sum(-1)
        if self.smoothing:
            diff = U @ self.D.T - self._first_block(u_prev.to(U.dtype))
            out = out + (diff @ self.S_bar * diff).sum(-1)
        return out


def condense(A: torch.Tensor, B: torch.Tensor, horizon: int, state_dim: int,
             Q: torch.Tensor, R: torch.Tensor, F: torch.Tensor, S=0.0) -> CondensedMPC:
    """M, C, Q_bar and the Hessian of Eq. 5 for z+ = A z + B u (see the module doc).

    Q, F: (n', n') or (n',) diagonal or a scalar; R, S: (m, m), (m,) or a scalar.

    >>> import torch
    >>> A = torch.tensor([[1.0, 0.1], [0.0, 1.0]], dtype=torch.float64)
    >>> B = torch.tensor([[0.0], [0.1]], dtype=torch.float64)
    >>> mpc = condense(A, B, horizon=3, state_dim=1, Q=1.0, R=0.0, F=1.0)
    >>> mpc.M.shape, mpc.C.shape, mpc.hessian.shape
    (torch.Size([3, 2]), torch.Size([3, 3]), torch.Size([3, 3]))
    >>> mpc.C[2].tolist()   # position at t+3 from u_t, u_t+1, u_t+2: 0.02, 0.01, 0
    [0.020000000000000004, 0.010000000000000002, 0.0]
    """
    n, m = B.shape
    if A.shape != (n, n):
        raise TkoopConfigError(f"A must be ({n}, {n}) to match B {tuple(B.shape)}, got "
                               f"{tuple(A.shape)}")
    if not 0 < state_dim <= n:
        raise TkoopConfigError(f"state_dim n' = {state_dim} must lie in [1, n = {n}]")
    if horizon < 1:
        raise TkoopConfigError("the horizon must be >= 1")
    dtype, device = A.dtype, A.device  # everything follows the model's operators
    Q = _as_matrix(Q, state_dim, "Q", device).to(dtype)
    F = _as_matrix(F, state_dim, "F", device).to(dtype)
    R = _as_matrix(R, m, "R", device).to(dtype)
    S = _as_matrix(S, m, "S", device).to(dtype)
    powers = [A[:state_dim]]  # P A^k, k = 1..H
    for _ in range(horizon - 1):
        powers.append(powers[-1] @ A)
    M = torch.cat(powers, 0)
    pab = [B[:state_dim]] + [p @ B for p in powers[:-1]]  # P A^k B, k = 0..H-1
    C = torch.zeros(horizon * state_dim, horizon * m, dtype=dtype, device=device)
    for k in range(horizon):  # row block k is x_{k+1}
        for j in range(k + 1):
            C[k * state_dim:(k + 1) * state_dim, j * m:(j + 1) * m] = pab[k - j]
    Q_bar = torch.block_diag(*([Q] * (horizon - 1) + [F]))
    R_bar = torch.block_diag(*([R] * horizon))
    S_bar = torch.block_diag(*([S] * horizon))
    eye = torch.eye(horizon * m, dtype=dtype, device=device)
    D = eye - torch.diag(torch.ones((horizon - 1) * m, dtype=dtype, device=device), -m)
    hessian = 2.0 * (C.T @ Q_bar @ C + R_bar + D.T @ S_bar @ D)
    hessian = 0.5 * (hessian + hessian.T)
    return CondensedMPC(M=M, C=C, Q_bar=Q_bar, R_bar=R_bar, hessian=hessian, D=D, S_bar=S_bar,
                        horizon=horizon, state_dim=state_dim, action_dim=m)
