"""Forward + backward per QP of Eq. 5: tkoop's torch backend against cvxpylayers.

    python benchmarks/mpc_backward.py                      # Go2- and G1-sized, batch 1/64/1024
    python benchmarks/mpc_backward.py --sizes go2 --batches 1 64 --cvx-batch-cap 4

What learning through the MPC needs per step (``tkoop.control.learning``): the first
actions U for a batch of (z0, X*) and the gradient of a loss L = <G, U> (G fixed, random)
with respect to z0, X* and the diagonal cost weights Q (over n') and R (over m). The torch
backend condenses the problem from the weights (autograd through M, C, Q_bar and the
Hessian), solves the box QP and differentiates it implicitly (:mod:`tkoop.control.diff`);
cvxpylayers differentiates its conic program (default solver). Problems as in
``mpc_solvers.py`` (random stable A, H = 16, boxes that bind on part of the inputs).
cvxpylayers is timed on at most ``--cvx-batch-cap`` problems of each batch (time per QP
is what is compared). On those problems the gradients are checked against cvxpylayers
solved tightly (SCS eps 1e-10, not timed): ``grad_rel_deviation`` = max |g_torch - g_tight|
/ max |g_tight| over z0, X*, Q and R, and ``cvx_default_grad_rel_deviation`` the same for the
timed default-tolerance solve (its loose tolerance, not the torch backend, dominates the
differences between the two timed backends). JSON last.
"""

from __future__ import annotations

import json
import time

import torch
from mpc_solvers import SIZES, parse_args, problem

from tkoop.control import build_cvxpy_mpc
from tkoop.control.box_qp import BoxQP
from tkoop.control.condensed import condense
from tkoop.control.diff import BoxQPFunction


def torch_forward_backward(A, B, z0, x_ref, q_diag, r_diag, u_lim, grad_out):
    """U and (dL/dz0, dL/dX*, dL/dq, dL/dr) with the torch backend, condensation included."""
    z0, x_ref = z0.clone().requires_grad_(), x_ref.clone().requires_grad_()
    q_diag, r_diag = q_diag.clone().requires_grad_(), r_diag.clone().requires_grad_()
    horizon, nx = x_ref.shape[1], x_ref.shape[2]
    mpc = condense(A, B, horizon, nx, q_diag, r_diag, q_diag)
    lower, upper = (-u_lim).repeat(horizon), u_lim.repeat(horizon)
    solver = BoxQP(mpc.hessian.detach(), lower, upper)
    U = BoxQPFunction.apply(mpc.hessian, mpc.linear_term(z0, x_ref), lower, upper, solver, None)
    (U * grad_out).sum().backward()
    return U.detach(), (z0.grad, x_ref.grad, q_diag.grad, r_diag.grad)


def cvx_forward_backward(layer, z0, x_ref, q_diag, r_diag, grad_out, **solver_args):
    """The same with cvxpylayers (weights enter as sqrt(diag))."""
    batch = z0.shape[0]
    z0, flat = z0.clone().requires_grad_(), x_ref.reshape(batch, -1).clone().requires_grad_()
    q_diag, r_diag = q_diag.clone().requires_grad_(), r_diag.clone().requires_grad_()
    horizon = x_ref.shape[1]
    # the cvxpy definition weighs stage k by diag(Q) (F = Q at the last stage)
    q_sqrt = q_diag.sqrt().repeat(horizon).expand(batch, -1)
    r_sqrt = r_diag.sqrt().repeat(horizon).expand(batch, -1)
    (U,) = layer(z0, flat, q_sqrt, r_sqrt, **({"solver_args": solver_args} if solver_args
                                              else {}))
    (U * grad_out.reshape(U.shape)).sum().backward()
    return U.detach(), (z0.grad, flat.grad.reshape(x_ref.shape), q_diag.grad, r_diag.grad)


def deviation(grads, reference) -> float:
    """max |g - g_ref| / max |g_ref| over the gradient tensors."""
    return max(float((a - b).abs().max() / b.abs().max().clamp_min(1e-12))
               for a, b in zip(grads, reference))


def main() -> None:
    args = parse_args(__doc__)
    rows = []
    for size in args.sizes:
        n, nx, m = SIZES[size]
        u_lim = torch.full((m,), 1.0, dtype=torch.float64)
        q_diag = torch.ones(nx, dtype=torch.float64)
        r_diag = torch.full((m,), 1e-3, dtype=torch.float64)
        A, B, _, _ = problem(n, nx, m, args.horizon, 1)
        mpc = condense(A, B, args.horizon, nx, q_diag, r_diag, q_diag)
        layer = build_cvxpy_mpc(mpc, -u_lim.numpy(), u_lim.numpy()).layer()
        for batch in args.batches:
            _, _, z0, x_ref = problem(n, nx, m, args.horizon, batch, seed=batch)
            grad_out = torch.randn(batch, args.horizon * m, dtype=torch.float64,
                                   generator=torch.Generator().manual_seed(1))
            start = time.perf_counter()
            torch_forward_backward(A, B, z0, x_ref, q_diag, r_diag, u_lim, grad_out)
            torch_time = (time.perf_counter() - start) / batch
            cap = min(batch, args.cvx_batch_cap)
            start = time.perf_counter()
            _, g_cvx = cvx_forward_backward(layer, z0[:cap], x_ref[:cap], q_diag, r_diag,
                                            grad_out[:cap])
            cvx_time = (time.perf_counter() - start) / cap
            # the weight gradients sum over the batch: compare on the same capped problems
            _, g_torch_cap = torch_forward_backward(A, B, z0[:cap], x_ref[:cap], q_diag, r_diag,
                                                    u_lim, grad_out[:cap])
            _, g_tight = cvx_forward_backward(layer, z0[:cap], x_ref[:cap], q_diag, r_diag,
                                              grad_out[:cap], eps=1e-10, max_iters=100_000)

            row = {"size": size, "n": n, "m": m, "batch": batch,
                   "torch_s_per_qp": torch_time, "cvxpylayers_s_per_qp": cvx_time,
                   "cvxpylayers_batch_timed": cap, "ratio": cvx_time / torch_time,
                   "grad_rel_deviation": deviation(g_torch_cap, g_tight),
                   "cvx_default_grad_rel_deviation": deviation(g_cvx, g_tight)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps({"benchmark": "mpc_backward", "rows": rows,
                      "ratio_at_largest_batch": {r["size"]: round(r["ratio"], 1) for r in rows
                                                 if r["batch"] == max(args.batches)}}))


if __name__ == "__main__":
    main()
