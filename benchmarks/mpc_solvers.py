"""Time per QP of Eq. 5: tkoop's torch backend against cvxpylayers and cvxpy + Clarabel.

    python benchmarks/mpc_solvers.py                       # Go2- and G1-sized, batch 1/64/1024
    python benchmarks/mpc_solvers.py --sizes go2 --batches 1 64 --cvx-batch-cap 8

Problems: random stable A (n x n), B (n x m), H = 16, Q = I, R = 1e-3 I, F = Q, boxes that
bind on part of the inputs. Both sides are timed as the median of ``--repeats`` calls
after one warm-up call (first-call costs such as thread start-up and canonicalisation left
out). The torch backend solves each batch cold (zero warm start);
cvxpylayers (default solver, and solver="MOREAU" when the moreau package is installed) and
Clarabel are timed on at most ``--cvx-batch-cap`` problems of the batch (time per QP is
what is compared). Deviation is max |u - u_clarabel| / (u_max - u_min) on the problems
Clarabel solved. The torch backend's time is also set against its floating-point work:
one (batch, Hm) x (Hm, Hm) float32 product per ADMM iteration (``torch_gflops`` counts only
those, so it is a lower bound on the rate; the float64 polish adds masked CG products).
Prints JSON last.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time

import numpy as np
import torch

from tkoop.control import LinearMPC, build_cvxpy_mpc
from tkoop.control.cvx import diagonal_weights

SIZES = {"go2": (384, 35, 12), "g1": (453, 53, 23)}


def problem(n: int, nx: int, m: int, horizon: int, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=g, dtype=torch.float64))
    A = q @ torch.diag(torch.rand(n, generator=g, dtype=torch.float64) * 0.3 + 0.69) @ q.T
    B = torch.randn(n, m, generator=g, dtype=torch.float64) * 0.1
    z0 = torch.randn(batch, n, generator=g, dtype=torch.float64)
    x_ref = torch.randn(batch, horizon, nx, generator=g, dtype=torch.float64)
    return A, B, z0, x_ref


def parse_args(doc: str) -> argparse.Namespace:
    """The options of the MPC benchmarks (this one and mpc_backward.py); sets the threads."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["go2", "g1"])
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 64, 1024])
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--cvx-batch-cap", type=int, default=4)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed calls after one untimed warm-up, median reported")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    return args


def timed(call, repeats: int):
    """(the result, the median wall seconds of ``repeats`` calls after one warm-up call)."""
    out = call()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = call()
        seconds.append(time.perf_counter() - start)
    return out, float(np.median(seconds))


def main() -> None:
    args = parse_args(__doc__)
    rows = []
    for size in args.sizes:
        n, nx, m = SIZES[size]
        u_lim = torch.full((m,), 1.0, dtype=torch.float64)
        for batch in args.batches:
            A, B, z0, x_ref = problem(n, nx, m, args.horizon, batch)
            start = time.perf_counter()
            mpc = LinearMPC(A, B, nx, args.horizon, 1.0, 1e-3, 1.0, -u_lim, u_lim)
            setup = time.perf_counter() - start
            q = mpc.condensed.linear_term(z0, x_ref)
            sol, seconds = timed(lambda: mpc.solver.solve(q), args.repeats)
            torch_time = seconds / batch
            d = q.shape[1]
            flops = 2 * batch * d * d * sol.iterations  # one GEMM (multiply-add) per iteration
            row = {"size": size, "n": n, "m": m, "batch": batch, "setup_s": setup,
                   "torch_s_per_qp": torch_time, "torch_iterations": sol.iterations,
                   "torch_gflops": flops / (torch_time * batch) / 1e9,
                   "torch_solved": float(sol.solved.float().mean())}
            cap = min(batch, args.cvx_batch_cap)
            cvx = build_cvxpy_mpc(mpc.condensed, -u_lim.numpy(), u_lim.numpy())
            q_sqrt, r_sqrt = (w.numpy() for w in diagonal_weights(mpc.condensed))
            flat_ref = x_ref.reshape(batch, -1)
            start = time.perf_counter()
            reference = np.stack([cvx.solve_clarabel(z0[i].numpy(), flat_ref[i].numpy(),
                                                     q_sqrt, r_sqrt) for i in range(cap)])
            row["clarabel_s_per_qp"] = (time.perf_counter() - start) / cap
            row["torch_max_deviation"] = float(np.abs(sol.U[:cap].numpy() - reference).max() / 2)
            solvers = [None] + (["MOREAU"] if importlib.util.find_spec("moreau") else [])
            for solver in solvers:
                name = f"cvxpylayers_{solver or 'default'}"
                layer = cvx.layer(**({"solver": solver} if solver else {}))
                (U,), seconds = timed(lambda: layer(z0[:cap], flat_ref[:cap],
                                                    torch.as_tensor(q_sqrt).expand(cap, -1),
                                                    torch.as_tensor(r_sqrt).expand(cap, -1)),
                                      args.repeats)
                row[f"{name}_s_per_qp"] = seconds / cap
                row[f"{name}_max_deviation"] = float(np.abs(U.detach().numpy() - reference).max()
                                                     / 2)
            fastest = min(v for k, v in row.items() if k.startswith("cvxpylayers")
                          and k.endswith("_s_per_qp"))
            row["speedup_vs_fastest_cvxpylayers"] = fastest / torch_time
            rows.append(row)
            print(json.dumps(row))
    print(json.dumps({"benchmark": "mpc_solvers", "rows": rows}))


if __name__ == "__main__":
    main()
