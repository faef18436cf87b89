"""Eq. 5 defined once in cvxpy, condensed over U and DPP-compliant.

Parameters: the current latent state z_t (n), the reference window X* (H n'), and the
square roots of the diagonal weights, sqrt(diag Q_bar) (H n') and sqrt(diag R_bar) (H m);
with action smoothing also the last applied action u_{-1} (m) and sqrt(diag S_bar) (H m).
Variables: U (H m), the tracking error e (H n') and the input differences d (H m):

.. math::

    \\min_{U, e, d} \\; \\| \\sqrt{q} \\odot e \\|_2^2 + \\| \\sqrt{r} \\odot U \\|_2^2
    + \\| \\sqrt{s} \\odot d \\|_2^2
    \\quad \\text{s.t.} \\quad e = M z_t + C U - X^*, \\quad d = D U - E u_{-1}, \\quad
    u_{min} \\le U \\le u_{max}

Every parameter enters affinely or multiplies a variable elementwise, so the problem is DPP
and :class:`cvxpylayers.torch.CvxpyLayer` differentiates it (the reference backend).
Clarabel solves the same problem object for the accuracy checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import torch

from tkoop.control.condensed import CondensedMPC
from tkoop.errors import TkoopConfigError


@dataclass
class CvxpyMPC:
    problem: cp.Problem
    z0: cp.Parameter
    x_ref: cp.Parameter
    q_sqrt: cp.Parameter
    r_sqrt: cp.Parameter
    U: cp.Variable
    u_prev: cp.Parameter | None = None  # with smoothing only
    s_sqrt: cp.Parameter | None = None

    @property
    def parameters(self) -> list[cp.Parameter]:
        extra = [self.u_prev, self.s_sqrt] if self.u_prev is not None else []
        return [self.z0, self.x_ref, self.q_sqrt, self.r_sqrt, *extra]

    def layer(self, **kwargs):
        """The differentiable cvxpylayers wrapper: (z0, x_ref, q_sqrt, r_sqrt[, u_prev,
        s_sqrt]) -> (U,)."""
        from cvxpylayers.torch import CvxpyLayer

        return CvxpyLayer(self.problem, parameters=self.parameters, variables=[self.U],
                          **kwargs)

    def solve_clarabel(self, z0: np.ndarray, x_ref: np.ndarray, q_sqrt: np.ndarray,
                       r_sqrt: np.ndarray, u_prev: np.ndarray | None = None,
                       s_sqrt: np.ndarray | None = None) -> np.ndarray:
        self.z0.value, self.x_ref.value = z0, x_ref
        self.q_sqrt.value, self.r_sqrt.value = q_sqrt, r_sqrt
        if self.u_prev is not None:
            self.u_prev.value, self.s_sqrt.value = u_prev, s_sqrt
        self.problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                           tol_feas=1e-12)
        return self.U.value


def diagonal_weights(mpc: CondensedMPC) -> tuple[torch.Tensor, ...]:
    """sqrt(diag Q_bar), sqrt(diag R_bar) (and sqrt(diag S_bar) with smoothing); the cvxpy
    definition takes diagonal weights."""
    mats = [("Q_bar", mpc.Q_bar), ("R_bar", mpc.R_bar)]
    if mpc.smoothing:
        mats.append(("S_bar", mpc.S_bar))
    for name, mat in mats:
        if not torch.equal(mat, torch.diag(torch.diagonal(mat))):
            raise TkoopConfigError(f"the cvxpy definition takes diagonal weights; {name} is not")
    return tuple(torch.diagonal(mat).sqrt() for _, mat in mats)


def build_cvxpy_mpc(mpc: CondensedMPC, u_min: np.ndarray, u_max: np.ndarray) -> CvxpyMPC:
    """The cvxpy problem of ``mpc`` with per-step bounds u_min, u_max (m,); with the
    smoothing term when ``mpc`` has S != 0."""
    M, C = mpc.M.detach().double().numpy(), mpc.C.detach().double().numpy()
    lower = np.tile(np.asarray(u_min, dtype=np.float64), mpc.horizon)
    upper = np.tile(np.asarray(u_max, dtype=np.float64), mpc.horizon)
    if (lower > upper).any():
        raise TkoopConfigError("u_min > u_max: the box is empty")
    n_x, n_u = C.shape
    z0 = cp.Parameter(M.shape[1], name="z0")
    x_ref = cp.Parameter(n_x, name="x_ref")
    q_sqrt = cp.Parameter(n_x, nonneg=True, name="q_sqrt")
    r_sqrt = cp.Parameter(n_u, nonneg=True, name="r_sqrt")
    U, e = cp.Variable(n_u, name="U"), cp.Variable(n_x, name="e")
    objective = cp.sum_squares(cp.multiply(q_sqrt, e)) + cp.sum_squares(cp.multiply(r_sqrt, U))
    constraints = [e == M @ z0 + C @ U - x_ref, U >= lower, U <= upper]
    u_prev = s_sqrt = None
    if mpc.smoothing:
        m = mpc.action_dim
        u_prev = cp.Parameter(m, name="u_prev")
        s_sqrt = cp.Parameter(n_u, nonneg=True, name="s_sqrt")
        d = cp.Variable(n_u, name="d")
        first = np.zeros((n_u, m))
        first[:m] = np.eye(m)  # E: u_prev into the first block
        constraints.append(d == mpc.D.detach().double().numpy() @ U - first @ u_prev)
        objective = objective + cp.sum_squares(cp.multiply(s_sqrt, d))
    problem = cp.Problem(cp.Minimize(objective), constraints)
    if not problem.is_dpp():
        raise AssertionError("the MPC problem must be DPP")
    return CvxpyMPC(problem, z0, x_ref, q_sqrt, r_sqrt, U, u_prev, s_sqrt)
