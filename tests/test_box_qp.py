"""The condensed MPC QP and the batched box-QP solver against cvxpy + Clarabel."""

from __future__ import annotations

import cvxpy as cp
import pytest
import torch

from tkoop import TkoopConfigError, TkoopDataError, TkoopSolverError
from tkoop.control import BoxQP, condense
from tkoop.suite import ControlConfig


def _stable_system(n: int, m: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=g, dtype=torch.float64))
    A = q @ torch.diag(torch.rand(n, generator=g, dtype=torch.float64) * 0.6 + 0.35) @ q.T
    return A, torch.randn(n, m, generator=g, dtype=torch.float64) * 0.5


def _clarabel(mpc, z0, x_ref, lower, upper):
    """Eq. 5 written directly in cvxpy (states as expressions of U), solved by Clarabel."""
    out = []
    for b in range(z0.shape[0]):
        U = cp.Variable(mpc.C.shape[1])
        err = mpc.M.numpy() @ z0[b].numpy() + mpc.C.numpy() @ U - x_ref[b].reshape(-1).numpy()
        cost = cp.quad_form(err, cp.psd_wrap(mpc.Q_bar.numpy())) + cp.quad_form(
            U, cp.psd_wrap(mpc.R_bar.numpy()))
        problem = cp.Problem(cp.Minimize(cost), [U >= lower.numpy(), U <= upper.numpy()])
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                      tol_feas=1e-12)
        out.append(torch.as_tensor(U.value))
    return torch.stack(out)


# default: float32 ADMM + float64 polish; full float64; a float32 phase cut short so that
# every row goes through the float64 fallback; the default on the Jacobi-scaled problem
SOLVER_MODES = {"mixed": {}, "float64": {"mixed_precision": False},
                "fallback": {"fast_iter": 20, "check_every": 20},
                "jacobi": {"scaling": "jacobi"}}


@pytest.mark.parametrize("mode", SOLVER_MODES)
@pytest.mark.parametrize("box", [10.0, 0.3])  # constraints inactive / active
def test_box_qp_matches_clarabel(box: float, mode: str) -> None:
    n, m, nx, H, N = 12, 3, 5, 6, 8
    A, B = _stable_system(n, m, 0)
    mpc = condense(A, B, H, nx, Q=torch.ones(nx), R=1e-2 * torch.ones(m), F=2 * torch.ones(nx))
    g = torch.Generator().manual_seed(1)
    z0 = torch.randn(N, n, generator=g, dtype=torch.float64)
    x_ref = torch.randn(N, H, nx, generator=g, dtype=torch.float64)
    lower = torch.full((H * m,), -box, dtype=torch.float64)
    upper = torch.full((H * m,), box, dtype=torch.float64)
    solver = BoxQP(mpc.hessian, lower, upper, **SOLVER_MODES[mode])
    sol = solver.solve(mpc.linear_term(z0, x_ref))
    if mode == "fallback":
        assert sol.iterations > 20  # the float64 phase ran
    reference = _clarabel(mpc, z0, x_ref, lower, upper)
    assert (sol.U - reference).abs().max() <= 1e-4 * 2 * box
    ours, theirs = mpc.cost(sol.U, z0, x_ref), mpc.cost(reference, z0, x_ref)
    assert ((ours - theirs).abs() / theirs.abs()).max() <= 1e-7
    assert bool(sol.solved.all())
    active = ((sol.U - lower).abs() < 1e-9) | ((upper - sol.U).abs() < 1e-9)
    assert bool(active.any()) == (box < 1.0)


def test_condensed_prediction_equals_simulation() -> None:
    A, B = _stable_system(7, 2, 3)
    mpc = condense(A, B, 4, 3, Q=1.0, R=0.0, F=1.0)
    z0 = torch.randn(1, 7, dtype=torch.float64)
    U = torch.randn(1, 8, dtype=torch.float64)
    z, xs = z0[0], []
    for k in range(4):
        z = A @ z + B @ U[0, 2 * k:2 * k + 2]
        xs.append(z[:3])
    torch.testing.assert_close((z0 @ mpc.M.T + U @ mpc.C.T)[0], torch.cat(xs))


def test_degenerate_problems_are_refused() -> None:
    A, B = _stable_system(6, 2, 4)
    mpc = condense(A, B, 3, 1, Q=1.0, R=0.0, F=1.0)  # 6 inputs, 3 outputs, R = 0
    box = torch.ones(6, dtype=torch.float64)
    with pytest.raises(TkoopSolverError, match="rank deficient.*R > 0"):
        BoxQP(mpc.hessian, -box, box)
    solver = BoxQP(mpc.hessian, -box, box, regularization=1e-6)  # documented fallback
    eig = torch.linalg.eigvalsh(mpc.hessian + 1e-6 * torch.eye(6, dtype=torch.float64))
    assert solver.condition_number == pytest.approx(float(eig[-1] / eig[0]), rel=1e-6)
    with pytest.raises(TkoopConfigError, match="u_min > u_max"):
        BoxQP(mpc.hessian + torch.eye(6, dtype=torch.float64), box, -box)
    ok = BoxQP(mpc.hessian + torch.eye(6, dtype=torch.float64), -box, box)
    with pytest.raises(TkoopDataError, match="NaN"):
        ok.solve(torch.full((2, 6), float("nan"), dtype=torch.float64))
    with pytest.raises(TkoopConfigError, match="q must be"):
        ok.solve(torch.zeros(2, 5, dtype=torch.float64))
    with pytest.raises(TkoopConfigError, match="A must be"):
        condense(torch.eye(3), torch.ones(4, 2), 2, 2, 1.0, 1.0, 1.0)


@pytest.mark.parametrize("row_by_row", [True, False])
@pytest.mark.parametrize("share_fixed", [0.2, 0.8, 0.5, 0.0, 1.0])
def test_active_set_solve_equals_the_reduced_system(share_fixed: float,
                                                    row_by_row: bool) -> None:
    """Both routes (solve on F when |F| <= |A|, through P = H^-1 on A otherwise), row by
    row with LAPACK (the CPU's) and batched with padding (the accelerators'), equal the
    reduced system H_FF U_F = -(q + H b)_F solved row by row with torch.linalg.solve."""
    from tkoop.control.box_qp import active_set_solve

    g = torch.Generator().manual_seed(3)
    d, n = 12, 24 if share_fixed == 0.5 else 6  # 0.5: rows on either side of |F| = |A|
    root = torch.randn(d, d, generator=g, dtype=torch.float64)
    H = root @ root.T + 0.1 * torch.eye(d, dtype=torch.float64)
    q = torch.randn(n, d, generator=g, dtype=torch.float64)
    fixed = torch.rand(n, d, generator=g) < share_fixed
    fixed[0] = False  # rows with different counts, one with none fixed
    values = torch.randn(n, d, generator=g, dtype=torch.float64)
    U = active_set_solve(H, torch.linalg.inv(H), fixed, values, q, row_by_row)
    for i in range(n):
        F, A = ~fixed[i], fixed[i]
        expected = values[i].clone()
        if F.any():
            rhs = -(q[i] + H[:, A] @ values[i, A])[F]
            expected[F] = torch.linalg.solve(H[F][:, F], rhs)
        torch.testing.assert_close(U[i], expected, atol=1e-10, rtol=1e-10)


def test_an_unknown_scaling_fails_where_the_config_is_built() -> None:
    """A typo in control.qp_scaling fails when the reproduction builds its ControlConfig,
    before any model is trained, not hours later at the first tracking solve."""
    ControlConfig(qp_scaling="jacobi")  # a known scaling builds
    choices = r"choose one of \('none', 'jacobi'\)"
    with pytest.raises(TkoopConfigError, match=rf"unknown control.qp_scaling 'jacob'; {choices}"):
        ControlConfig(qp_scaling="jacob")
    box = torch.ones(2, dtype=torch.float64)
    with pytest.raises(TkoopConfigError, match="unknown scaling 'ruiz'"):
        BoxQP(torch.eye(2, dtype=torch.float64), -box, box, scaling="ruiz")


def test_active_set_solve_keeps_autograd_on_the_batched_route() -> None:
    """Inputs that require grad take the batched solve by default (its gradient is
    autograd's, checked against central differences in float64); the LAPACK row loop,
    which autograd cannot see through, refuses them when asked for by name."""
    from tkoop.control.box_qp import active_set_solve

    g = torch.Generator().manual_seed(4)
    d, n = 6, 3
    root = torch.randn(d, d, generator=g, dtype=torch.float64)
    H = root @ root.T + 0.5 * torch.eye(d, dtype=torch.float64)
    P = torch.linalg.inv(H)
    fixed = torch.zeros(n, d, dtype=torch.bool)
    fixed[:, :2] = True
    fixed[1, 4] = True
    values = torch.randn(n, d, generator=g, dtype=torch.float64)
    q = torch.randn(n, d, generator=g, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(n, d, generator=g, dtype=torch.float64)
    (grad,) = torch.autograd.grad((active_set_solve(H, P, fixed, values, q) * weights).sum(), q)
    eps, numeric = 1e-6, torch.zeros_like(q)
    with torch.no_grad():
        for i in range(n):
            for j in range(d):
                step = torch.zeros_like(q)
                step[i, j] = eps
                up = (active_set_solve(H, P, fixed, values, q + step) * weights).sum()
                down = (active_set_solve(H, P, fixed, values, q - step) * weights).sum()
                numeric[i, j] = (up - down) / (2 * eps)
    torch.testing.assert_close(grad, numeric, atol=1e-7, rtol=1e-6)
    with torch.no_grad():  # no graph wanted: the row loop, the same answer
        torch.testing.assert_close(active_set_solve(H, P, fixed, values, q, True),
                                   active_set_solve(H, P, fixed, values, q, False))
    with pytest.raises(TkoopConfigError, match="row_by_row=True.*outside autograd"):
        active_set_solve(H, P, fixed, values, q, row_by_row=True)

