"""A batched solver for box-constrained QPs that share one Hessian:

.. math::

    \\min_{l \\le U \\le u} \\tfrac12 U^\\top \\mathcal H U + q_b^\\top U, \\qquad b = 1..N

ADMM in OSQP's form (constraint matrix I, over-relaxation alpha = 1.6, step
rho = sqrt(lambda_min lambda_max) of the Hessian), with (H + rho I)^{-1} computed once per
model, so one iteration is one (N, d) x (d, d) product. The iterations run in float32 (half
the memory traffic of float64, twice the GEMM rate) and, as soon as a row's active set has
settled, the row is *polished* in float64: the reduced equality-constrained problem on the
free set is solved directly (:func:`active_set_solve`), and the polished point is
kept where it satisfies the KKT conditions (feasible, zero gradient on free entries,
gradient pointing outward on active ones) to ``kkt_tol``. The KKT test is the acceptance
criterion, so float32 never decides the answer: rows it cannot settle continue in float64
with OSQP's primal/dual residual stop and the dual-based polish.

Scaling. ``scaling="jacobi"`` runs all of the above on the equilibrated problem in
v = D^{-1} U with D = diag(H)^{-1/2}: D H D has a unit diagonal and the box stays a box,
[l / D, u / D]; U = D v is clamped back into [l, u] (a few ulps), and the KKT residual
reported is the original problem's. ADMM's rate depends on the Hessian's conditioning, and
an MPC whose inputs act with very different strengths (a humanoid's hips against its
ankles, 0.05 to 11 in B's column norms on Flat-G1) has a Hessian conditioned at 1e7, where
ADMM stalls; Jacobi scaling brings it to 1e4 (OSQP scales by default for this reason, with
Ruiz equilibration). ``"none"`` (the default) iterates on H itself.

Fixed inputs. Entries whose box is a point in every row (a humanoid's PD-held joints,
whose reference range is their default target) are eliminated before iterating: with
U_X = b fixed, the rest solves min 1/2 U_F^T H_FF U_F + (q_F + H_FX b)^T U_F, a smaller
problem (Flat-G1: 192 of 368 inputs free) whose solver is built once per fixed set
(``eliminate_fixed=False``: iterate on them too, as before).

Unconverged rows. A row that still misses the KKT test after ``max_iter`` float64
iterations is returned as the better (by KKT residual) of its ADMM iterate z and its
polished point; both lie in the box, so the answer is always a feasible input sequence.
``BoxQPSolution.solved`` flags such rows; callers count them
(:class:`tkoop.control.mpc.LinearMPC` keeps a running count, the tracking metrics report
the share) or refuse them (``on_unconverged="raise"`` in the MPC policy).
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from scipy.linalg import lapack

from tkoop.errors import TkoopConfigError, TkoopDataError, TkoopSolverError
from tkoop.options import QP_SCALINGS

if TYPE_CHECKING:
    import threadpoolctl

SCALINGS = QP_SCALINGS


def check_scaling(scaling: str, name: str = "scaling") -> str:
    """Returns ``scaling`` if it is one of :data:`SCALINGS`, else raises
    :class:`TkoopConfigError` naming ``name`` (the option as the caller spells it) and the
    choices; called where a config is built, so that a typo fails before any training."""
    if scaling not in SCALINGS:
        raise TkoopConfigError(f"unknown {name} {scaling!r}; choose one of {SCALINGS}")
    return scaling


@dataclass
class BoxQPSolution:
    U: torch.Tensor  # (N, d) solution
    dual: torch.Tensor  # (N, d) scaled ADMM dual (warm start of the next solve)
    iterations: int  # ADMM iterations
    primal_residual: torch.Tensor  # (N,) ||U_admm - Z||_inf
    kkt_residual: torch.Tensor  # (N,) max violation of the KKT conditions at U
    polished: torch.Tensor  # (N,) bool: the polished point was kept

    @property
    def solved(self) -> torch.Tensor:
        return self.kkt_residual <= self.kkt_tol

    kkt_tol: float = 1e-6  # the solver's acceptance threshold


class BoxQP:
    """Factorises once; :meth:`solve` handles any batch of linear terms."""

    def __init__(self, hessian: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor, *,
                 rho: float | None = None, alpha: float = 1.6, eps_abs: float = 1e-7,
                 eps_rel: float = 1e-7, max_iter: int = 4000, kkt_tol: float = 1e-6,
                 regularization: float = 0.0,
                 mixed_precision: bool = True, fast_iter: int = 1000, check_every: int = 20,
                 scaling: str = "none", eliminate_fixed: bool = True) -> None:
        check_scaling(scaling)
        d = hessian.shape[0]
        if hessian.shape != (d, d):
            raise TkoopConfigError(f"the Hessian must be square, got {tuple(hessian.shape)}")
        lower = torch.as_tensor(lower, dtype=hessian.dtype, device=hessian.device)
        upper = torch.as_tensor(upper, dtype=hessian.dtype, device=hessian.device)
        if lower.shape != (d,) or upper.shape != (d,):
            raise TkoopConfigError(f"bounds must have shape ({d},)")
        if (lower > upper).any():
            bad = int((lower > upper).nonzero()[0])
            raise TkoopConfigError(f"u_min > u_max at entry {bad} ({float(lower[bad])} > "
                                   f"{float(upper[bad])}): the box is empty")
        if not torch.isfinite(hessian).all():
            raise TkoopDataError("the Hessian holds NaN or inf: the model's A or B is not finite")
        hessian = 0.5 * (hessian + hessian.T) + regularization * torch.eye(
            d, dtype=hessian.dtype, device=hessian.device)
        eig = torch.linalg.eigvalsh(hessian)
        lam_min, lam_max = float(eig[0]), float(eig[-1])
        if lam_min <= 1e-12 * max(lam_max, 1e-300):
            raise TkoopSolverError(
                f"the MPC Hessian is rank deficient (eigenvalues in [{lam_min:.3g}, "
                f"{lam_max:.3g}]): the inputs are not all determined by the cost. Use R > 0, "
                f"or pass regularization=eps to add eps I")
        # the problem as given (the KKT residual reported), then the one ADMM iterates on
        self.original_hessian, self.original_lower, self.original_upper = hessian, lower, upper
        self.scale: torch.Tensor | None = None  # D: U = D v
        if scaling == "jacobi":
            self.scale = torch.diagonal(hessian).rsqrt()
            hessian = self.scale[:, None] * hessian * self.scale[None, :]
            lower, upper = lower / self.scale, upper / self.scale
            eig = torch.linalg.eigvalsh(hessian)
            lam_min, lam_max = float(eig[0]), float(eig[-1])
        self.hessian, self.lower, self.upper = hessian, lower, upper
        self.rho = rho or math.sqrt(lam_min * lam_max)
        self.alpha, self.eps_abs, self.eps_rel = alpha, eps_abs, eps_rel
        self.max_iter, self.kkt_tol = max_iter, kkt_tol
        eye = torch.eye(d, dtype=hessian.dtype, device=hessian.device)
        self.inverse = torch.cholesky_inverse(torch.linalg.cholesky(hessian + self.rho * eye))
        self.hessian_inverse = torch.cholesky_inverse(torch.linalg.cholesky(hessian))  # polish
        wide = hessian.dtype == torch.float64
        self.working_dtype = torch.float32 if (mixed_precision and wide) else hessian.dtype
        self.fast_iter, self.check_every = fast_iter, check_every
        # a reduced problem's solver takes the same options (its own rho)
        self._options = dict(rho=rho, alpha=alpha, eps_abs=eps_abs, eps_rel=eps_rel,
                             max_iter=max_iter, kkt_tol=kkt_tol, mixed_precision=mixed_precision,
                             fast_iter=fast_iter, check_every=check_every, scaling=scaling)
        # fixed set -> (solver of the free entries, H_XF)
        self._reduced: dict[bytes, tuple[BoxQP, torch.Tensor]] = {}
        self.eliminate_fixed = eliminate_fixed
        self.last_iterations = 0  # ADMM iterations of the last solve (both phases)
        self.last_solution: BoxQPSolution | None = None  # of the last solve
        self.diag = torch.diagonal(hessian).clone()
        self.condition_number = lam_max / lam_min  # of the problem ADMM iterates on

    # ------------------------------------------------------------------------------------
    def solve(self, q: torch.Tensor, warm_start: torch.Tensor | None = None,
              dual: torch.Tensor | None = None, lower: torch.Tensor | None = None,
              upper: torch.Tensor | None = None) -> BoxQPSolution:
        """Solves the N problems with linear terms ``q`` (N, d); ``lower``/``upper`` (N, d)
        replace the solver's shared bounds for this call (e.g. DKAC's virtual inputs).

        Two phases. (1) ADMM in ``working_dtype`` (float32 when the problem is float64 and
        ``mixed_precision``): every ``check_every`` iterations the active set (z at a bound)
        is read, and where it has not changed since the last check (or since the warm start)
        the rows are polished in full precision (:meth:`_polish_active`); rows whose polished
        point meets the KKT conditions to ``kkt_tol`` are done. (2) Rows still open after
        ``fast_iter`` iterations continue in full precision with OSQP's residual stop and the
        dual-based polish.
        """
        if q.ndim != 2 or q.shape[1] != self.hessian.shape[0]:
            raise TkoopConfigError(f"q must be (N, {self.hessian.shape[0]}), got {tuple(q.shape)}")
        if not torch.isfinite(q).all():
            raise TkoopDataError("the QP's linear term holds NaN or inf (NaN state or reference)")
        lo_given = self.original_lower if lower is None else lower
        hi_given = self.original_upper if upper is None else upper
        if lower is not None and (lo_given > hi_given).any():
            raise TkoopConfigError("lower > upper in the per-call bounds: the box is empty")
        if self.eliminate_fixed:
            point = hi_given == lo_given
            fixed = point if point.ndim == 1 else point.all(0)
            if bool(fixed.any()):
                return self._solve_reduced(fixed, q, warm_start, dual, lo_given, hi_given)
        q_given, D = q, self.scale
        if D is not None:  # into the equilibrated coordinates v = U / D
            q, lo, hi = q * D, lo_given / D, hi_given / D
            warm_start = None if warm_start is None else warm_start / D
        else:
            lo, hi = lo_given, hi_given
        z = (torch.zeros_like(q) if warm_start is None else warm_start.clone()).clamp(lo, hi)
        w = torch.zeros_like(q) if dual is None else dual.clone()
        U, done, z, w, iterations = self._fast_phase(q, z, w, lo, hi, warm_start is not None)
        polished = done.clone()
        if not bool(done.all()):
            rows = (~done).nonzero().squeeze(-1)
            row_lo = lo if lo.ndim == 1 else lo[rows]
            row_hi = hi if hi.ndim == 1 else hi[rows]
            z_r, w_r, extra = self._admm(q[rows], z[rows], w[rows], row_lo, row_hi,
                                         self.max_iter)
            U_r, pol_r = self._polish(z_r, w_r, q[rows], row_lo, row_hi)
            U, z, w = U.index_copy(0, rows, U_r), z.index_copy(0, rows, z_r), \
                w.index_copy(0, rows, w_r)
            polished = polished.index_copy(0, rows, pol_r)
            iterations += extra
        x = torch.addmm(-(q @ self.inverse), z - w, self.rho * self.inverse)
        if D is not None:
            U = torch.minimum(torch.maximum(U * D, lo_given), hi_given)
        self.last_iterations = iterations
        self.last_solution = BoxQPSolution(
            U=U, dual=w, iterations=iterations, primal_residual=(x - z).abs().amax(-1),
            kkt_residual=self.kkt_residual(U, q_given, lo_given, hi_given), polished=polished,
            kkt_tol=self.kkt_tol)
        return self.last_solution

    def _solve_reduced(self, fixed: torch.Tensor, q: torch.Tensor,
                       warm_start: torch.Tensor | None, dual: torch.Tensor | None,
                       lower: torch.Tensor, upper: torch.Tensor) -> BoxQPSolution:
        """:meth:`solve` with the entries ``fixed`` (d,) at their point box in every row
        eliminated (the module doc's "Fixed inputs")."""
        n = q.shape[0]
        lower, upper = lower.expand(n, -1), upper.expand(n, -1)
        free = (~fixed).nonzero().squeeze(-1)
        U = lower.clone()  # the fixed entries, exactly
        hessian = self.original_hessian
        if free.numel():
            key = fixed.cpu().numpy().tobytes()
            if key not in self._reduced:
                self._reduced[key] = (BoxQP(hessian[free][:, free], self.original_lower[free],
                                            self.original_upper[free], **self._options),
                                      hessian[fixed][:, free])
            sub, coupling = self._reduced[key]
            q_free = q[:, free] + lower[:, fixed] @ coupling
            pick = (lambda t: None if t is None else t[:, free])
            part = sub.solve(q_free, pick(warm_start), pick(dual), lower[:, free],
                             upper[:, free])
            U[:, free] = part.U
            iterations, primal, polished = part.iterations, part.primal_residual, part.polished
            w = torch.zeros_like(q)
            w[:, free] = part.dual
        else:
            iterations, w = 0, torch.zeros_like(q)
            primal = torch.zeros(n, dtype=q.dtype, device=q.device)
            polished = torch.ones(n, dtype=torch.bool, device=q.device)
        self.last_iterations = iterations
        self.last_solution = BoxQPSolution(
            U=U, dual=w, iterations=iterations, primal_residual=primal,
            kkt_residual=self.kkt_residual(U, q, lower, upper), polished=polished,
            kkt_tol=self.kkt_tol)
        return self.last_solution

    def _fast_phase(self, q, z, w, lo, hi, warm: bool):
        """ADMM in the working precision with exact polishes of settled active sets."""
        n, dt = q.shape[0], self.working_dtype
        U = z.clone()
        done = torch.zeros(n, dtype=torch.bool, device=q.device)
        if self.fast_iter <= 0:
            return U, done, z, w, 0
        inv = self.inverse.to(dt)
        lo_w, hi_w = lo.to(dt), hi.to(dt)
        z_w, w_w = z.to(dt), w.to(dt)
        rho_inv, q_inv = self.rho * inv, -(q.to(dt) @ inv)
        previous = (z_w <= lo_w, z_w >= hi_w) if warm else None
        iterations = 0
        for iterations in range(1, self.fast_iter + 1):
            _, z_w = self._step(z_w, w_w, q_inv, rho_inv, lo_w, hi_w)
            if iterations % self.check_every:
                continue
            at_low, at_up = z_w <= lo_w, z_w >= hi_w
            if previous is not None:
                settled = ~done & (at_low == previous[0]).all(-1) & (at_up == previous[1]).all(-1)
                rows = settled.nonzero().squeeze(-1)
                if rows.numel():
                    row_lo = lo if lo.ndim == 1 else lo[rows]
                    row_hi = hi if hi.ndim == 1 else hi[rows]
                    U_r = self._polish_active(at_low[rows], at_up[rows],
                                              q[rows], row_lo, row_hi)
                    ok = self._kkt(U_r, q[rows], row_lo, row_hi) <= self.kkt_tol
                    U[rows[ok]] = U_r[ok]
                    done[rows[ok]] = True
                    if bool(done.all()):
                        break
            previous = (at_low, at_up)
        return U, done, z_w.to(q.dtype), w_w.to(q.dtype), iterations

    def _step(self, z, w, q_inv, rho_inv, lo, hi):
        """One ADMM iteration: x = (H + rho I)^-1 (rho (z - w) - q), over-relaxed
        x_hat = alpha x + (1 - alpha) z, z+ = clamp(x_hat + w), w += x_hat - z+ (in place)."""
        x = torch.addmm(q_inv, z - w, rho_inv)
        x_hat = torch.lerp(z, x, self.alpha)
        z_new = torch.clamp(x_hat + w, lo, hi)
        w.add_(x_hat).sub_(z_new)
        return x, z_new

    def _admm(self, q, z, w, lo, hi, max_iter):
        """OSQP's ADMM with its primal/dual residual stop (the full-precision phase)."""
        H, rho = self.hessian, self.rho
        rho_inv, q_inv = rho * self.inverse, -(q @ self.inverse)
        iterations = 0
        for iterations in range(1, max_iter + 1):
            x, z_new = self._step(z, w, q_inv, rho_inv, lo, hi)
            if iterations % 10 == 0 or iterations == max_iter:
                primal = (x - z_new).abs().amax(-1)
                dual_res = rho * (z_new - z).abs().amax(-1)
                scale = torch.maximum(x.abs().amax(-1), z_new.abs().amax(-1))
                grad_scale = torch.maximum((x @ H).abs().amax(-1), q.abs().amax(-1))
                if bool((primal <= self.eps_abs + self.eps_rel * scale).all()
                        and (dual_res <= self.eps_abs + self.eps_rel * grad_scale).all()):
                    z = z_new
                    break
            z = z_new
        return z, w, iterations

    def kkt_residual(self, U: torch.Tensor, q: torch.Tensor, lower: torch.Tensor | None = None,
                     upper: torch.Tensor | None = None) -> torch.Tensor:
        """Max violation of: l <= U <= u; g_i = 0 where l < U_i < u; g_i >= 0 at l; g_i <= 0
        at u (g = H U + q), relative to the gradient's scale, for the problem as given. (N,)"""
        lower = self.original_lower if lower is None else lower
        upper = self.original_upper if upper is None else upper
        return _kkt_violation(self.original_hessian, U, q, lower, upper)

    def _kkt(self, U: torch.Tensor, q: torch.Tensor, lower: torch.Tensor,
             upper: torch.Tensor) -> torch.Tensor:
        """:meth:`kkt_residual` of the problem ADMM iterates on (the acceptance test)."""
        return _kkt_violation(self.hessian, U, q, lower, upper)

    def _polish(self, z: torch.Tensor, w: torch.Tensor, q: torch.Tensor, lower: torch.Tensor,
                upper: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Polish with the active set read from the ADMM duals y = rho w (OSQP's rule)."""
        y = self.rho * w  # y < 0: lower bound active, y > 0: upper bound active
        tol = 1e-9 * (1.0 + y.abs().amax(-1, keepdim=True))
        x = self._polish_active(y < -tol, y > tol, q, lower, upper)
        better = self._kkt(x, q, lower, upper) <= self._kkt(z, q, lower, upper)
        return torch.where(better[:, None], x, z), better

    def _polish_active(self, at_low: torch.Tensor, at_up: torch.Tensor, q: torch.Tensor,
                       lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
        """Exact solve on the free set F of a given active set (entries fixed at their
        bounds): :func:`active_set_solve` with the precomputed H^-1."""
        fixed = at_low | at_up
        x_fixed = torch.where(at_low, lower, torch.where(at_up, upper, torch.zeros_like(q)))
        return active_set_solve(self.hessian, self.hessian_inverse, fixed, x_fixed, q)


def _kkt_violation(hessian: torch.Tensor, U: torch.Tensor, q: torch.Tensor,
                   lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """:meth:`BoxQP.kkt_residual` for a given Hessian."""
    g = U @ hessian + q
    scale = 1.0 + q.abs().amax(-1, keepdim=True)
    span = (upper - lower).clamp_min(1e-12)
    at_low = (U - lower) <= 1e-9 * span
    at_up = (upper - U) <= 1e-9 * span
    violation = torch.where(at_low & ~at_up, (-g).clamp_min(0), g.abs())
    violation = torch.where(at_up & ~at_low, g.clamp_min(0), violation)
    violation = torch.where(at_low & at_up, torch.zeros_like(g), violation)
    infeasible = (lower - U).clamp_min(0) + (U - upper).clamp_min(0)
    return ((violation / scale).amax(-1)).maximum((infeasible / span).amax(-1))


def _padded_block(matrix: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Per row, the indices of ``mask`` (first, padded to the batch's largest count k) and
    the principal submatrix matrix[idx, idx] (n, k, k). Padding position p indexes row and
    column d + p of ``matrix`` bordered by a k x k identity, so the padded block is the
    identity and, with a zero right-hand side there (:func:`_pad`), the padded entries
    solve to 0 (one gather, no masking pass over the blocks)."""
    n, d = mask.shape
    counts = mask.sum(-1)
    k = int(counts.max())
    order = torch.argsort((~mask).to(torch.int8), dim=-1, stable=True)[:, :k]
    positions = torch.arange(k, device=mask.device)
    idx = torch.where(positions[None] < counts[:, None], order, d + positions[None])
    bordered = torch.nn.functional.pad(matrix, (0, k, 0, k))
    bordered[d:, d:].diagonal().fill_(1.0)
    return idx, bordered[idx[:, :, None], idx[:, None, :]]


def _pad(x: torch.Tensor, k: int) -> torch.Tensor:
    """(n, d) -> (n, d + k) with zero columns where :func:`_padded_block`'s padding points."""
    return torch.nn.functional.pad(x, (0, k))


def active_set_solve(hessian: torch.Tensor, hessian_inverse: torch.Tensor, fixed: torch.Tensor,
                     values: torch.Tensor, q: torch.Tensor,
                     row_by_row: bool | None = None) -> torch.Tensor:
    """argmin 1/2 U^T H U + q^T U subject to U_A = b_A (A: ``fixed``, b: ``values``), per row,
    by a direct solve on whichever of the free set F or the active set A is smaller:

    .. math::

        \\mathcal H_{FF} U_F = -(q + \\mathcal H b)_F
        \\quad\\text{or, with } P = \\mathcal H^{-1}, \\quad
        P_{AA} \\lambda = b_A + (P q)_A, \\; U = P (E_A \\lambda - q)

    (the second from the KKT conditions H U + q = E_A lambda). H_FF and P_AA are principal
    submatrices of SPD matrices, hence SPD: one Cholesky solve a row.

    ``row_by_row`` (default: on the CPU, where no input requires grad) solves each row at
    its own size min(|F|, |A|) with LAPACK's posv, outside autograd; otherwise (default on
    accelerators, and for inputs that require grad) the batch is one batched Cholesky of
    blocks padded to the batch's largest size, on the set (F or A) that is smaller for the
    whole batch. On the CPU torch's batched Cholesky factorises one matrix after another
    and adds a copy and a triangle-zeroing pass a matrix, so the row loop is faster there
    (Go2 size, batch 1024, 2 threads: the polish 0.16-0.21 s -> 0.066 s a solve,
    ``benchmarks/qp_phases.py``)."""
    if not bool(fixed.any()):
        return -(q @ hessian_inverse)
    inputs = (hessian, hessian_inverse, values, q)
    graded = torch.is_grad_enabled() and any(t.requires_grad for t in inputs)
    if row_by_row is None:
        row_by_row = q.device.type == "cpu" and not graded
    elif row_by_row and (graded or any(t.device.type != "cpu" for t in inputs)):
        raise TkoopConfigError("active_set_solve(row_by_row=True) takes CPU tensors outside "
                               "autograd; leave row_by_row=None to pick the batched solve")
    if row_by_row:
        return _active_set_solve_rows(hessian, hessian_inverse, fixed, values, q)
    d = q.shape[1]
    k_free, k_fixed = int((~fixed).sum(-1).max()), int(fixed.sum(-1).max())
    if k_free == 0:
        return values.clone()
    if k_free <= k_fixed:  # solve on the free set
        b = torch.where(fixed, values, torch.zeros_like(values))
        idx, block = _padded_block(hessian, ~fixed)
        k = idx.shape[1]
        rhs = _pad(-q - b @ hessian, k).gather(1, idx)
        u_free = _cholesky_solve(block, rhs)
        return _pad(b, k).scatter_add(1, idx, u_free)[:, :d]
    U = -(q @ hessian_inverse)
    idx, block = _padded_block(hessian_inverse, fixed)
    k = idx.shape[1]
    rhs = _pad(values - U, k).gather(1, idx)
    lam = _cholesky_solve(block, rhs)
    full = _pad(torch.zeros_like(q), k).scatter_add(1, idx, lam)[:, :d]
    return torch.where(fixed, values, (full - q) @ hessian_inverse)


def _active_set_solve_rows(hessian: torch.Tensor, hessian_inverse: torch.Tensor,
                           fixed: torch.Tensor, values: torch.Tensor,
                           q: torch.Tensor) -> torch.Tensor:
    """:func:`active_set_solve` row by row on the CPU, each row on the smaller of its F and
    A, unpadded. The two GEMMs (-(q + H b) and P (E_A lambda - q)) stay batched. Outside
    autograd (the caller's check): inputs that carry grad under ``no_grad`` are detached."""
    hessian, hessian_inverse, values, q = (t.detach() for t in
                                           (hessian, hessian_inverse, values, q))
    b = torch.where(fixed, values, torch.zeros_like(values))
    on_fixed = 2 * fixed.sum(-1) < fixed.shape[1]  # |A| < |F|
    rhs_free = (-q - b @ hessian).contiguous().numpy()  # route F: H_FF U_F = rhs_F
    rhs_fixed = (b + q @ hessian_inverse).contiguous().numpy()  # A: P_AA lambda = rhs_A
    H, P = (m.contiguous().numpy() for m in (hessian, hessian_inverse))
    u_free, lam = b.clone(), torch.zeros_like(q)
    with _one_blas_thread():
        _posv_rows(H, P, fixed.numpy(), on_fixed.numpy(), rhs_free, rhs_fixed,
                   u_free.numpy(), lam.numpy())
    through_fixed = torch.where(fixed, b, (lam - q) @ hessian_inverse)
    return torch.where(on_fixed[:, None], through_fixed, u_free)


def _posv_rows(H: np.ndarray, P: np.ndarray, mask: np.ndarray, on_fixed: np.ndarray,
               rhs_free: np.ndarray, rhs_fixed: np.ndarray, u_free: np.ndarray,
               lam: np.ndarray) -> None:
    """Row i: posv on H_FF (into ``u_free``) or, where ``on_fixed``, on P_AA (into ``lam``);
    the principal block is one ``take`` of the flat matrix (faster than ``np.ix_``)."""
    posv = lapack.get_lapack_funcs("posv", (H,))
    d = mask.shape[1]
    for i in range(mask.shape[0]):
        idx = np.flatnonzero(mask[i] if on_fixed[i] else ~mask[i])
        if idx.size == 0:
            continue
        matrix = (P if on_fixed[i] else H).ravel().take(idx[:, None] * d + idx)
        rhs = (rhs_fixed if on_fixed[i] else rhs_free)[i, idx]
        _, x, info = posv(matrix, rhs, lower=1)
        if info != 0:  # a principal block of an SPD matrix: only a broken Hessian gets here
            raise TkoopSolverError(f"the polish's reduced system is not positive definite "
                                   f"(LAPACK posv info {info}); the MPC Hessian is not SPD")
        (lam if on_fixed[i] else u_free)[i, idx] = x


def _one_blas_thread() -> contextlib.AbstractContextManager:
    """Every BLAS but torch's (numpy's and scipy's OpenBLAS, which posv runs in) at one
    thread while the row loop runs: their pools, woken by a call, spin on the cores torch's
    threads then need (measured at Go2 size, 2 threads: the ADMM products after an
    unlimited loop ran at 52-66 GFLOP/s against 92-108)."""
    return _blas_controller().limit(limits=1, user_api="blas")


@functools.cache
def _blas_controller() -> threadpoolctl.ThreadpoolController:
    import threadpoolctl

    return threadpoolctl.ThreadpoolController()


def _cholesky_solve(block: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """block^-1 rhs for SPD blocks (n, k, k) and right-hand sides (n, k)."""
    factor = torch.linalg.cholesky_ex(block).L  # SPD by construction: no error check sync
    return torch.cholesky_solve(rhs.unsqueeze(-1), factor).squeeze(-1)


def masked_solve(hessian: torch.Tensor, free: torch.Tensor, rhs: torch.Tensor,
                 iterations: int | None = None, x0: torch.Tensor | None = None,
                 rtol: float = 1e-13) -> torch.Tensor:
    """Solves H_FF w_F = rhs_F per row (w = 0 off F) by Jacobi-preconditioned CG, from
    ``x0`` when given (the polish starts from the ADMM point: fewer iterations)."""
    free = free.to(rhs.dtype)
    b = free * rhs

    def apply(p: torch.Tensor) -> torch.Tensor:
        return free * ((free * p) @ hessian) + (1 - free) * p

    precond = free * torch.diagonal(hessian) + (1 - free)
    x = torch.zeros_like(b) if x0 is None else free * x0
    r = b - apply(x)
    s = r / precond
    p = s.clone()
    rs = (r * s).sum(-1, keepdim=True)
    b_norm = b.norm(dim=-1, keepdim=True).clamp_min(1e-300)
    for _ in range(iterations or 4 * rhs.shape[-1]):
        if bool((r.norm(dim=-1, keepdim=True) <= rtol * b_norm).all()):
            break
        Ap = apply(p)
        step = rs / (p * Ap).sum(-1, keepdim=True).clamp_min(1e-300)
        x = x + step * p
        r = r - step * Ap
        s = r / precond
        rs_new = (r * s).sum(-1, keepdim=True)
        p = s + (rs_new / rs.clamp_min(1e-300)) * p
        rs = rs_new
    return free * x
