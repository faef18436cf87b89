"""solve_mpc: torch backend against cvxpy + Clarabel and cvxpylayers; gradients by finite
differences; the authors' closed form."""

from __future__ import annotations

import pytest
import torch

from tkoop import TkoopDataError
from tkoop.control import LinearMPC, released_closed_form, solve_mpc

N, M_IN, NX, H = 10, 2, 4, 5


def _problem(seed: int = 0, batch: int = 4):
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(N, N, generator=g, dtype=torch.float64))
    A = q @ torch.diag(torch.rand(N, generator=g, dtype=torch.float64) * 0.5 + 0.45) @ q.T
    B = torch.randn(N, M_IN, generator=g, dtype=torch.float64) * 0.5
    z0 = torch.randn(batch, N, generator=g, dtype=torch.float64)
    x_ref = torch.randn(batch, H, NX, generator=g, dtype=torch.float64)
    return A, B, z0, x_ref


WEIGHTS = dict(Q=torch.ones(NX, dtype=torch.float64), R=0.05 * torch.ones(M_IN,
                                                                           dtype=torch.float64),
               F=3 * torch.ones(NX, dtype=torch.float64))


@pytest.mark.parametrize("box", [20.0, 0.4])
def test_backends_agree(box: float) -> None:
    A, B, z0, x_ref = _problem()
    lo, hi = -box * torch.ones(M_IN, dtype=torch.float64), box * torch.ones(M_IN,
                                                                            dtype=torch.float64)
    ours = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=hi)
    clarabel = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=hi, backend="cvxpy")
    layers = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=hi, backend="cvxpylayers")
    assert ours.shape == (4, H, M_IN)
    assert (ours - clarabel).abs().max() <= 1e-4 * 2 * box
    assert (layers - clarabel).abs().max() <= 1e-4 * 2 * box


@pytest.mark.parametrize("box", [20.0, 0.4])
def test_smoothing_term_backends_agree(box: float) -> None:
    """Eq. 5 plus sum_j ||u_j - u_{j-1}||_S^2: torch, Clarabel and cvxpylayers agree, and the
    condensed cost equals the sum written out by hand."""
    A, B, z0, x_ref = _problem(4)
    lo, hi = -box * torch.ones(M_IN, dtype=torch.float64), box * torch.ones(M_IN,
                                                                            dtype=torch.float64)
    u_prev = torch.linspace(-0.3, 0.3, 4 * M_IN, dtype=torch.float64).reshape(4, M_IN)
    S = torch.tensor([2.0, 0.5], dtype=torch.float64)
    args = dict(**WEIGHTS, u_min=lo, u_max=hi, S=S, u_prev=u_prev)
    ours = solve_mpc(A, B, z0, x_ref, **args)
    clarabel = solve_mpc(A, B, z0, x_ref, **args, backend="cvxpy")
    layers = solve_mpc(A, B, z0, x_ref, **args, backend="cvxpylayers")
    assert (ours - clarabel).abs().max() <= 1e-4 * 2 * box
    assert (layers - clarabel).abs().max() <= 1e-4 * 2 * box
    plain = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=hi)
    steps = lambda U: torch.diff(torch.cat([u_prev[:, None], U], 1), dim=1)
    # the smoothing term pulls the plan together: smaller input steps than without it
    assert (steps(ours) ** 2 * S).sum() < 0.9 * (steps(plain) ** 2 * S).sum()
    from tkoop.control import condense

    mpc = condense(A, B, H, NX, WEIGHTS["Q"], WEIGHTS["R"], WEIGHTS["F"], S)
    U = ours.reshape(4, -1)
    x, by_hand = z0.clone(), torch.zeros(4, dtype=torch.float64)
    for k in range(H):
        x = x @ A.T + ours[:, k] @ B.T
        w = WEIGHTS["F"] if k == H - 1 else WEIGHTS["Q"]
        by_hand += ((x[:, :NX] - x_ref[:, k]) ** 2 * w).sum(-1)
    by_hand += (ours ** 2 * WEIGHTS["R"]).sum((1, 2)) + (steps(ours) ** 2 * S).sum((1, 2))
    torch.testing.assert_close(mpc.cost(U, z0, x_ref, u_prev), by_hand)


def test_per_row_bounds_match_clarabel_and_their_gradient_finite_differences() -> None:
    """LinearMPC.solve(u_min, u_max) with a different box per row: each row equals Clarabel
    on that row's box, and dU/d(bound) matches central differences."""
    A, B, z0, x_ref = _problem(5, batch=3)
    lo = torch.tensor([[-0.2, -1.0], [-0.05, -0.3], [-2.0, 0.1]], dtype=torch.float64)
    hi = torch.tensor([[0.3, 1.0], [0.05, 0.2], [2.0, 0.4]], dtype=torch.float64)
    tight = {"kkt_tol": 1e-10}
    wide = 10 * torch.ones(M_IN, dtype=torch.float64)
    mpc = LinearMPC(A, B, NX, H, WEIGHTS["Q"], WEIGHTS["R"], WEIGHTS["F"], -wide, wide,
                    **tight)
    lo_g, hi_g = lo.clone().requires_grad_(True), hi.clone().requires_grad_(True)
    U = mpc.solve(z0, x_ref, u_min=lo_g, u_max=hi_g)
    for b in range(3):
        row = solve_mpc(A, B, z0[b:b + 1], x_ref[b:b + 1], **WEIGHTS, u_min=lo[b],
                        u_max=hi[b], backend="cvxpy")
        assert (U[b:b + 1] - row).abs().max() <= 1e-6
    assert bool((U.detach() >= lo[:, None] - 1e-9).all() and (U.detach() <= hi[:, None]
                                                               + 1e-9).all())
    weights = torch.linspace(0.5, 1.5, 3 * H * M_IN, dtype=torch.float64).reshape(3, H, M_IN)
    (U * weights).sum().backward()
    eps = 1e-6

    def objective(low, high):
        return float((mpc.solve(z0, x_ref, u_min=low, u_max=high) * weights).sum())

    active = 0
    for which, bound, grad in (("lo", lo, lo_g.grad), ("hi", hi, hi_g.grad)):
        for b in range(3):
            for j in range(M_IN):
                plus, minus = bound.clone(), bound.clone()
                plus[b, j] += eps
                minus[b, j] -= eps
                if which == "lo":
                    numeric = (objective(plus, hi) - objective(minus, hi)) / (2 * eps)
                else:
                    numeric = (objective(lo, plus) - objective(lo, minus)) / (2 * eps)
                assert float(grad[b, j]) == pytest.approx(numeric, rel=1e-4, abs=1e-6)
                active += abs(numeric) > 1e-3
    assert active >= 3  # the boxes bind: the check covers non-zero bound gradients


def test_ill_conditioned_inputs_and_held_joints_match_clarabel() -> None:
    """A humanoid's MPC in small: inputs of very different strength (B's columns 8, 0.05
    and 1: a Hessian conditioned beyond 1e5) and one input whose box is a point in every row
    (a PD-held joint), another a point in one row only. Plain and Jacobi-scaled ADMM both
    equal Clarabel row by row, the held input sits exactly at its value (it is eliminated:
    one reduced solver, built once), the KKT residual is the original problem's, and
    scaling takes fewer iterations. The gradient through the scaled, reduced solve matches
    central differences."""
    m = 3
    A, _, z0, x_ref = _problem(7, batch=4)
    g = torch.Generator().manual_seed(8)
    B = torch.randn(N, m, generator=g, dtype=torch.float64) * torch.tensor(
        [8.0, 0.05, 1.0], dtype=torch.float64)
    ones = torch.ones(NX, dtype=torch.float64)
    weights = dict(Q=ones, R=1e-3 * torch.ones(m, dtype=torch.float64), F=ones)
    lo = torch.tensor([[-0.3, -1.0, 0.2]] * 4, dtype=torch.float64)
    hi = torch.tensor([[0.3, 1.0, 0.2]] * 4, dtype=torch.float64)
    lo[1, 0] = hi[1, 0] = 0.1  # a point box in one row only: stays in the reduced problem
    wide = 10 * torch.ones(m, dtype=torch.float64)
    plans, iterations, condition = {}, {}, {}
    for scaling in ("none", "jacobi"):
        mpc = LinearMPC(A, B, NX, H, weights["Q"], weights["R"], weights["F"], -wide, wide,
                        scaling=scaling, max_iter=20000)
        plans[scaling] = mpc.solve(z0, x_ref, u_min=lo, u_max=hi)
        solution = mpc.solver.last_solution
        iterations[scaling] = solution.iterations
        condition[scaling] = mpc.solver.condition_number  # the problem ADMM iterates on
        assert bool(solution.solved.all()), scaling
        assert len(mpc.solver._reduced) == 1  # eliminated: one solver of the free entries
        assert torch.equal(plans[scaling][:, :, 2], torch.full((4, H), 0.2, dtype=torch.float64))
        assert torch.equal(plans[scaling][1, :, 0], torch.full((H,), 0.1, dtype=torch.float64))
    assert condition["none"] > 1e5 and condition["jacobi"] < condition["none"] / 10, condition
    for b in range(4):
        row = solve_mpc(A, B, z0[b:b + 1], x_ref[b:b + 1], **weights, u_min=lo[b],
                        u_max=hi[b], backend="cvxpy")
        for scaling, plan in plans.items():
            assert (plan[b:b + 1] - row).abs().max() <= 1e-6, (scaling, b)
    assert iterations["jacobi"] < iterations["none"], iterations
    # gradient of a weighted sum of the plan with respect to the initial latent state
    mpc = LinearMPC(A, B, NX, H, weights["Q"], weights["R"], weights["F"], -wide, wide,
                    scaling="jacobi", kkt_tol=1e-10)
    z = z0.clone().requires_grad_(True)
    weight = torch.linspace(0.5, 1.5, 4 * H * m, dtype=torch.float64).reshape(4, H, m)
    (mpc.solve(z, x_ref, u_min=lo, u_max=hi) * weight).sum().backward()
    eps = 1e-6
    for b, j in ((0, 0), (2, 3), (3, 9)):
        plus, minus = z0.clone(), z0.clone()
        plus[b, j] += eps
        minus[b, j] -= eps
        numeric = float(((mpc.solve(plus, x_ref, u_min=lo, u_max=hi)
                          - mpc.solve(minus, x_ref, u_min=lo, u_max=hi)) * weight).sum()) / (
            2 * eps)
        assert float(z.grad[b, j]) == pytest.approx(numeric, rel=1e-4, abs=1e-6)


def test_unconverged_solves_are_counted_and_feasible() -> None:
    """With too few iterations the solver misses the KKT test: the rows are flagged and
    counted, and the returned plan still lies in the box (the stated fallback)."""
    A, B, z0, x_ref = _problem(6, batch=8)
    lo, hi = -0.3 * torch.ones(M_IN, dtype=torch.float64), 0.3 * torch.ones(M_IN,
                                                                            dtype=torch.float64)
    starved = LinearMPC(A, B, NX, H, WEIGHTS["Q"], WEIGHTS["R"], WEIGHTS["F"], lo, hi,
                        max_iter=2, fast_iter=0)
    U = starved.solve(z0, x_ref)
    flagged = starved.last_unconverged
    assert int(flagged.sum()) >= 1 and starved.unconverged == int(flagged.sum())
    assert starved.solves == 8
    assert bool((U >= lo - 1e-12).all() and (U <= hi + 1e-12).all())
    good = LinearMPC(A, B, NX, H, WEIGHTS["Q"], WEIGHTS["R"], WEIGHTS["F"], lo, hi)
    good.solve(z0, x_ref)
    assert good.unconverged == 0 and not bool(good.last_unconverged.any())


def test_torch_gradients_match_finite_differences_and_cvxpylayers() -> None:
    A, B, z0, x_ref = _problem(1, batch=2)
    lo, hi = -0.5 * torch.ones(M_IN, dtype=torch.float64), 0.5 * torch.ones(M_IN,
                                                                            dtype=torch.float64)
    weights = torch.linspace(0.5, 1.5, 2 * H * M_IN, dtype=torch.float64).reshape(2, H, M_IN)
    q_diag = WEIGHTS["Q"].clone().requires_grad_(True)

    # central differences at eps 1e-6 need U to ~1e-12: a tighter KKT test than control needs
    tight = {"kkt_tol": 1e-10}

    def objective(z, r, qd, backend="torch"):
        U = solve_mpc(A, B, z, r, Q=qd, R=WEIGHTS["R"], F=WEIGHTS["F"], u_min=lo, u_max=hi,
                      backend=backend, **(tight if backend == "torch" else {}))
        return (U * weights).sum()

    z = z0.clone().requires_grad_(True)
    r = x_ref.clone().requires_grad_(True)
    objective(z, r, q_diag).backward()
    eps = 1e-6
    for tensor, grad in ((z0, z.grad), (x_ref, r.grad), (WEIGHTS["Q"], q_diag.grad)):
        flat = tensor.reshape(-1)
        for index in (0, flat.numel() // 2, flat.numel() - 1):
            plus, minus = tensor.clone(), tensor.clone()
            plus.reshape(-1)[index] += eps
            minus.reshape(-1)[index] -= eps
            args_p = [plus if tensor is t else t for t in (z0, x_ref, WEIGHTS["Q"])]
            args_m = [minus if tensor is t else t for t in (z0, x_ref, WEIGHTS["Q"])]
            numeric = (objective(*args_p) - objective(*args_m)) / (2 * eps)
            assert float(grad.reshape(-1)[index]) == pytest.approx(float(numeric), rel=1e-5,
                                                                   abs=1e-7)
    z2 = z0.clone().requires_grad_(True)
    objective(z2, x_ref, WEIGHTS["Q"], backend="cvxpylayers").backward()
    torch.testing.assert_close(z2.grad, z.grad, rtol=1e-3, atol=1e-4)


def test_warm_start_reuses_the_factorisation() -> None:
    A, B, z0, x_ref = _problem(2)
    lo, hi = -torch.ones(M_IN, dtype=torch.float64), torch.ones(M_IN, dtype=torch.float64)
    mpc = LinearMPC(A, B, NX, H, WEIGHTS["Q"], WEIGHTS["R"], WEIGHTS["F"], lo, hi)
    cold = mpc.solve(z0, x_ref)
    cold_iterations = mpc.solver.last_iterations
    warm = mpc.solve(z0, x_ref, warm_start=cold)
    # both meet the KKT conditions to kkt_tol = 1e-6, so they agree to ~1e-6 (range 2)
    torch.testing.assert_close(warm, cold, atol=1e-5, rtol=0)
    assert mpc.solver.last_iterations < cold_iterations
    assert LinearMPC.shift(cold)[:, :-1].equal(cold[:, 1:])


def test_released_closed_form_is_least_squares_then_clamp() -> None:
    A, B, z0, x_ref = _problem(3)
    big = 1e3 * torch.ones(4, M_IN, dtype=torch.float64)
    free = released_closed_form(A, B, z0, x_ref, -big, big)
    same = solve_mpc(A, B, z0, x_ref, Q=1.0, R=1e-12, F=1.0, u_min=-big[0], u_max=big[0],
                     regularization=0.0)
    torch.testing.assert_close(free, same, atol=1e-5, rtol=1e-5)
    low, high = -0.1 * torch.ones(4, M_IN, dtype=torch.float64), 0.2 * torch.ones(
        4, M_IN, dtype=torch.float64)
    clamped = released_closed_form(A, B, z0, x_ref, low, high)
    torch.testing.assert_close(clamped, free.clamp(-0.1, 0.2))


def test_nan_state_gives_an_error_not_an_action() -> None:
    A, B, z0, x_ref = _problem()
    z0[1, 3] = float("nan")
    with pytest.raises(TkoopDataError, match="NaN"):
        solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=-torch.ones(M_IN), u_max=torch.ones(M_IN))


def _exact_linear(cls=None, **kw):
    """A Koopman model whose latent dynamics are x+ = F x + G u exactly (g' = 0)."""
    from tkoop.models import KoopmanModel

    cls = cls or KoopmanModel
    torch.manual_seed(0)
    model = cls(NX, M_IN, NX + 3, hidden=8, blocks=1, **kw)
    g = torch.Generator().manual_seed(5)
    F = torch.linalg.qr(torch.randn(NX, NX, generator=g))[0] * 0.9
    G = torch.randn(NX, M_IN, generator=g)
    with torch.no_grad():
        model.lift_net.final.weight.zero_()
        model.lift_net.final.bias.zero_()
        if hasattr(model, "A"):
            model.A.weight.zero_()
            model.A.weight[:NX, :NX] = F
            model.B.weight.zero_()
            model.B.weight[:NX] = G
        else:
            model.A_k.zero_()
            model.A_k[:, :NX, :NX] = F
            model.B_k.zero_()
            model.B_k[:, :NX] = G
    return model, F, G


def test_mpc_policy_recovers_the_actions_behind_a_reachable_reference() -> None:
    from tensordict import TensorDict

    from tkoop.control.policy import KoopmanMPCPolicy, as_policy_module
    from tkoop.models import LocalKoopmanModel

    for cls in (None, LocalKoopmanModel):
        kw = {"num_clusters": 2} if cls else {}
        model, F, G = _exact_linear(cls, **kw)
        if cls:
            model.gmm.fit(torch.randn(50, NX), seed=0)
        g = torch.Generator().manual_seed(6)
        u_true = 0.3 * torch.rand(3, H, M_IN, generator=g) - 0.15
        x0 = torch.randn(3, NX, generator=g)
        x, ref = x0, []
        for k in range(H):
            x = x @ F.T + u_true[:, k] @ G.T
            ref.append(x)
        policy = KoopmanMPCPolicy(model, H, -torch.ones(M_IN), torch.ones(M_IN), Q=1.0,
                                  R=1e-9)
        module = as_policy_module(policy)
        td = module(TensorDict(state=x0, reference=torch.stack(ref, 1), batch_size=[3]))
        torch.testing.assert_close(td["action"], u_true[:, 0], atol=1e-4, rtol=0)


def test_per_robot_boxes_in_every_policy_branch() -> None:
    """Per-robot bounds (the authors' reference-range clamp) in the Koopman, DKRL (per
    cluster) and DKAC (virtual input) branches: a box that contains the true actions
    changes nothing, a degenerate box [a, a] returns a, and every action lies in its box."""
    from tkoop.control.policy import KoopmanMPCPolicy
    from tkoop.models import ControlAffineKoopmanModel, LocalKoopmanModel

    g = torch.Generator().manual_seed(7)
    u_true = 0.3 * torch.rand(3, H, M_IN, generator=g) - 0.15
    x0 = torch.randn(3, NX, generator=g)
    lo = torch.tensor([[-0.5, -0.5], [0.1, -0.02], [-0.2, 0.3]])
    hi = torch.tensor([[0.5, 0.5], [0.1, 0.04], [0.2, 0.3]])  # row 1 entry 0, row 2 entry 1:
    fixed = lo == hi                                            # degenerate boxes
    for cls, kw in ((None, {}), (LocalKoopmanModel, {"num_clusters": 2}),
                    (ControlAffineKoopmanModel, {})):
        if cls is ControlAffineKoopmanModel:
            torch.manual_seed(0)
            model = cls(NX, M_IN, NX + 3, hidden=8, blocks=1)
            ref = torch.randn(3, H, NX, generator=g)
        else:
            model, F, G = _exact_linear(cls, **kw)
            if cls:
                model.gmm.fit(torch.randn(50, NX), seed=0)
            x, ref = x0, []
            for k in range(H):
                x = x @ F.T + u_true[:, k] @ G.T
                ref.append(x)
            ref = torch.stack(ref, 1)
        policy = KoopmanMPCPolicy(model, H, -torch.ones(M_IN), torch.ones(M_IN), R=1e-9)
        u = policy(x0, ref, lo, hi)
        assert bool(((u >= lo - 1e-6) & (u <= hi + 1e-6)).all()), cls
        torch.testing.assert_close(u[fixed], lo[fixed], atol=1e-6, rtol=0)
        if cls is not ControlAffineKoopmanModel:
            policy.reset()
            wide = policy(x0, ref, -0.9 * torch.ones(3, M_IN), 0.9 * torch.ones(3, M_IN))
            torch.testing.assert_close(wide, u_true[:, 0], atol=1e-4, rtol=0)


class _LinearDelta(torch.nn.Module):
    """x_bar+ = x_bar + G u with an identity normaliser (a stand-in delta model)."""

    def __init__(self) -> None:
        super().__init__()
        from tkoop.models import StateNormalizer

        self.normalizer = StateNormalizer(torch.zeros(2), torch.ones(2))
        self.G = torch.tensor([[1.0], [0.5]])

    def rollout_normalized(self, x0, actions):
        out, x = [], x0
        for h in range(actions.shape[1]):
            x = x + actions[:, h] @ self.G.T
            out.append(x)
        return torch.stack(out, 1)


def test_sampling_mpc_finds_the_input_behind_the_reference() -> None:
    from tkoop.control.sampling import SamplingMPCPolicy

    policy = SamplingMPCPolicy(_LinearDelta(), 3, torch.tensor([-1.0]), torch.tensor([1.0]),
                               num_candidates=512, iterations=4, elites=32, R=0.0)
    x0 = torch.zeros(2, 2)
    u_star = torch.tensor([0.4, -0.7])
    ref = torch.stack([(h + 1) * u_star[:, None] * torch.tensor([1.0, 0.5]) for h in range(3)], 1)
    action = policy(x0, ref)
    torch.testing.assert_close(action[:, 0], u_star, atol=0.05, rtol=0)
    with pytest.raises(TkoopDataError, match="NaN"):
        policy(torch.full((2, 2), float("nan")), ref)


def test_torch_backend_matches_clarabel_on_a_trained_model() -> None:
    """A Koopman model after a few Adam steps of Eq. 6 on a nonlinear system, in float64."""
    from tensordict import TensorDict

    from tkoop.models import KoopmanModel
    from tkoop.objectives import KoopmanKStepLoss

    torch.manual_seed(0)
    model = KoopmanModel(NX, M_IN, 16, hidden=16, blocks=1).double()
    loss = KoopmanKStepLoss(model)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(9)
    u = torch.randn(32, 9, M_IN, generator=g, dtype=torch.float64)
    x = [torch.randn(32, NX, generator=g, dtype=torch.float64)]
    for t in range(8):  # x+ = tanh(x) * 0.9 + 0.3 u-mix: a mildly nonlinear plant
        x.append(0.9 * torch.tanh(x[-1]) + 0.3 * u[:, t].repeat(1, 2)[:, :NX])
    td = TensorDict(state=torch.stack(x, 1), action=u, batch_size=[32, 9])
    for _ in range(30):
        out = loss(td)
        opt.zero_grad()
        (out["loss_linear"] + out["loss_recon"]).backward()
        opt.step()
    A, B = (w.detach() for w in model.operators())
    z0 = model.encode(td["state"][:4, 0]).detach()
    x_ref = model.normalizer.normalize(td["state"][:4, 1:H + 1]).detach()
    for box in (5.0, 0.2):
        lo = -box * torch.ones(M_IN, dtype=torch.float64)
        ours = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=-lo)
        clarabel = solve_mpc(A, B, z0, x_ref, **WEIGHTS, u_min=lo, u_max=-lo, backend="cvxpy")
        assert (ours - clarabel).abs().max() <= 1e-4 * 2 * box
