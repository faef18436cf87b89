"""Linear MPC of Eq. 5 on a Koopman model: the functional entry point and the cached solver.

``solve_mpc(A, B, z0, x_ref, Q, R, F, u_min, u_max, backend=...)`` returns U (batch, H, m)
with z0 (batch, n), x_ref (batch, H, n') the references of steps t+1..t+H in the model's
normalised state coordinates, Q weighting steps t+1..t+H-1, F step t+H, R every input and
u_min, u_max (m,); S > 0 adds the action-smoothing term sum_j ||u_j - u_{j-1}||_S^2 with
u_{-1} = ``u_prev`` (batch, m), the last applied action (not in the paper; S = 0 default).
Backends:

- ``"torch"`` (hot path): condensation in torch, the batched ADMM + polish solver of
  :mod:`tkoop.control.box_qp`, implicit-differentiation backward (:mod:`tkoop.control.diff`);
- ``"cvxpylayers"``: the cvxpy definition of :mod:`tkoop.control.cvx` through CvxpyLayer
  (differentiable reference; SCS run to eps 1e-10 unless ``solver_args`` say otherwise);
- ``"cvxpy"``: the same definition solved by Clarabel (accuracy reference, no gradients).

:func:`released_closed_form` is the authors' released controller: the unconstrained
least-squares solution with Q = I on the state part, R = 0, F = Q, then the actions
clamped to the reference actions' range (docs/references.md, "The MPC's action clamp").
"""

from __future__ import annotations

import torch

from tkoop.control.box_qp import BoxQP
from tkoop.control.condensed import CondensedMPC, condense
from tkoop.control.cvx import build_cvxpy_mpc, diagonal_weights
from tkoop.control.diff import BoxQPFunction
from tkoop.errors import TkoopConfigError, TkoopDataError

BACKENDS = ("torch", "cvxpylayers", "cvxpy")


def module_device(module: torch.nn.Module) -> torch.device:
    """Where ``module``'s parameters (or buffers) live; the CPU for a module with neither."""
    for tensor in (*module.parameters(), *module.buffers()):
        return tensor.device
    return torch.device("cpu")


def _check(A, B, z0, x_ref, u_min, u_max) -> tuple[int, int, int, int]:
    n, m = B.shape
    if A.shape != (n, n):
        raise TkoopConfigError(f"A {tuple(A.shape)} and B {tuple(B.shape)} do not match")
    if z0.ndim != 2 or z0.shape[1] != n:
        raise TkoopConfigError(f"z0 must be (batch, {n}), got {tuple(z0.shape)}")
    if x_ref.ndim != 3 or x_ref.shape[0] != z0.shape[0]:
        raise TkoopConfigError(f"x_ref must be (batch, H, n'), got {tuple(x_ref.shape)}")
    if tuple(torch.as_tensor(u_min).shape) != (m,) or tuple(torch.as_tensor(u_max).shape) != (m,):
        raise TkoopConfigError(f"u_min and u_max must have shape ({m},)")
    if not (torch.isfinite(z0).all() and torch.isfinite(x_ref).all()):
        raise TkoopDataError("the latent state or the reference holds NaN or inf: no action "
                             "is computed from a broken state")
    return n, m, x_ref.shape[1], x_ref.shape[2]


class LinearMPC:
    """Eq. 5 for one model: condensed and factorised once, then :meth:`solve` per step."""

    def __init__(self, A: torch.Tensor, B: torch.Tensor, state_dim: int, horizon: int,
                 Q, R, F, u_min: torch.Tensor, u_max: torch.Tensor, *, S=0.0,
                 regularization: float = 0.0, **solver_kwargs) -> None:
        self.condensed: CondensedMPC = condense(A, B, horizon, state_dim, Q, R, F, S)
        dtype, device = self.condensed.hessian.dtype, self.condensed.hessian.device
        self.lower = torch.as_tensor(u_min, dtype=dtype, device=device).repeat(horizon)
        self.upper = torch.as_tensor(u_max, dtype=dtype, device=device).repeat(horizon)
        self.regularization = regularization
        self.solver = BoxQP(self.condensed.hessian.detach(), self.lower, self.upper,
                            regularization=regularization, **solver_kwargs)
        self.horizon, self.action_dim = horizon, B.shape[1]
        self.solves = 0  # QPs solved so far (rows), and of them not meeting the KKT test
        self.unconverged = 0

    @property
    def last_unconverged(self) -> torch.Tensor:
        """(batch,) bool: rows of the last solve that missed the KKT test (the solver then
        returns its best feasible point; see :mod:`tkoop.control.box_qp`)."""
        return ~self.solver.last_solution.solved

    def solve(self, z0: torch.Tensor, x_ref: torch.Tensor,
              warm_start: torch.Tensor | None = None, u_min: torch.Tensor | None = None,
              u_max: torch.Tensor | None = None, u_prev: torch.Tensor | None = None
              ) -> torch.Tensor:
        """U (batch, H, m); ``warm_start`` (batch, H, m), e.g. :meth:`shift` of the last U;
        ``u_min``/``u_max`` (batch, m) override the bounds per row for this call; ``u_prev``
        (batch, m) is the last applied action (needed when S != 0)."""
        q = self.condensed.linear_term(z0, x_ref, u_prev)
        hessian = self.condensed.hessian
        if self.regularization:
            hessian = hessian + self.regularization * torch.eye(
                hessian.shape[0], dtype=hessian.dtype, device=hessian.device)
        flat = None if warm_start is None else warm_start.reshape(z0.shape[0], -1)
        lower, upper = self.lower, self.upper
        if u_min is not None:
            lower = u_min.to(q.device, q.dtype).repeat(1, self.horizon)
            upper = u_max.to(q.device, q.dtype).repeat(1, self.horizon)
        U = BoxQPFunction.apply(hessian, q, lower, upper, self.solver, flat)
        self.solves += z0.shape[0]
        self.unconverged += int(self.last_unconverged.sum())
        return U.reshape(z0.shape[0], self.horizon, self.action_dim)

    @staticmethod
    def shift(U: torch.Tensor) -> torch.Tensor:
        """The previous solution moved one step ahead, its last input repeated."""
        return torch.cat([U[:, 1:], U[:, -1:]], 1).detach()


def solve_mpc(A: torch.Tensor, B: torch.Tensor, z0: torch.Tensor, x_ref: torch.Tensor, Q, R, F,
              u_min: torch.Tensor, u_max: torch.Tensor, *, backend: str = "torch", S=0.0,
              u_prev: torch.Tensor | None = None, **kwargs) -> torch.Tensor:
    """Solves Eq. 5 for a batch of states; see the module doc for shapes and backends.

    A double integrator (position, velocity; dt = 0.1 s) asked to reach position 1 within
    H = 5 steps, force boxed to |u| <= 1: the box binds on the first inputs.

    >>> import torch
    >>> A = torch.tensor([[1.0, 0.1], [0.0, 1.0]], dtype=torch.float64)
    >>> B = torch.tensor([[0.0], [0.1]], dtype=torch.float64)
    >>> z0 = torch.zeros(1, 2, dtype=torch.float64)
    >>> x_ref = torch.ones(1, 5, 1, dtype=torch.float64)   # position reference, n' = 1
    >>> U = solve_mpc(A, B, z0, x_ref, Q=1.0, R=1e-4, F=1.0,
    ...               u_min=-torch.ones(1, dtype=torch.float64),
    ...               u_max=torch.ones(1, dtype=torch.float64))
    >>> U.shape
    torch.Size([1, 5, 1])
    >>> bool(U.abs().max() <= 1.0 + 1e-9), round(float(U[0, 0, 0]), 6)
    (True, 1.0)
    """
    _, m, horizon, state_dim = _check(A, B, z0, x_ref, u_min, u_max)
    if backend == "torch":
        return LinearMPC(A, B, state_dim, horizon, Q, R, F, u_min, u_max, S=S,
                         **kwargs).solve(z0, x_ref, u_prev=u_prev)
    if backend not in BACKENDS:
        raise TkoopConfigError(f"unknown backend {backend!r}; choose one of {BACKENDS}")
    condensed = condense(A, B, horizon, state_dim, Q, R, F, S)
    weights = diagonal_weights(condensed)  # q_sqrt, r_sqrt[, s_sqrt]
    problem = build_cvxpy_mpc(condensed, torch.as_tensor(u_min).double().numpy(),
                              torch.as_tensor(u_max).double().numpy())
    flat_ref = x_ref.reshape(x_ref.shape[0], -1)
    batch = z0.shape[0]
    if condensed.smoothing and u_prev is None:
        raise TkoopConfigError("S != 0 needs u_prev, the last applied action (batch, m)")
    if backend == "cvxpylayers":
        # cvxpylayers' default SCS tolerance leaves errors of ~1e-3 in U; tighten it
        kwargs.setdefault("solver_args", {"eps": 1e-10, "max_iters": 100_000})
        layer = problem.layer()
        params = [z0.double(), flat_ref.double(), weights[0].double().expand(batch, -1),
                  weights[1].double().expand(batch, -1)]
        if condensed.smoothing:
            params += [u_prev.double(), weights[2].double().expand(batch, -1)]
        (U,) = layer(*params, **kwargs)
        return U.to(z0.dtype).reshape(batch, horizon, m)
    w = [v.detach().double().numpy() for v in weights]
    rows = []
    for b in range(batch):
        extra = (u_prev[b].detach().double().numpy(), w[2]) if condensed.smoothing else ()
        rows.append(torch.as_tensor(problem.solve_clarabel(
            z0[b].detach().double().numpy(), flat_ref[b].detach().double().numpy(), w[0],
            w[1], *extra)))
    return torch.stack(rows).to(z0.dtype).reshape(batch, horizon, m)


def released_closed_form(A: torch.Tensor, B: torch.Tensor, z0: torch.Tensor,
                         x_ref: torch.Tensor, action_low: torch.Tensor,
                         action_high: torch.Tensor) -> torch.Tensor:
    """The authors' ``Torch_MPC``: U = -(C^T C)^+ C^T (M z0 - X*) (Q = I on x, R = 0, F = Q),
    then each input clamped to [action_low, action_high] (batch, m): the range of each env's
    reference actions. The least-squares solve replaces their ``torch.inverse`` (same answer
    when C^T C is invertible, the minimum-norm one when it is not)."""
    _, m, horizon, state_dim = _check(A, B, z0, x_ref, action_low[0], action_high[0])
    condensed = condense(A, B, horizon, state_dim, Q=1.0, R=0.0, F=1.0)
    target = x_ref.reshape(z0.shape[0], -1) - z0 @ condensed.M.T  # C U = X* - M z0
    U = torch.linalg.lstsq(condensed.C, target.T).solution.T  # one factorisation, all envs
    U = U.reshape(z0.shape[0], horizon, m)
    return torch.maximum(torch.minimum(U, action_high[:, None]), action_low[:, None])
