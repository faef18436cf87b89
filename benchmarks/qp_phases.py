"""Where the batched box QP's time goes: ADMM iterations against the float64 polish, beside
the machine's large-GEMM rate (the reference: what the cores can do).

    python benchmarks/qp_phases.py                      # Go2 size, batch 1024, 2 threads
    python benchmarks/qp_phases.py --size g1 --threads 1

The problem is benchmarks/mpc_solvers.py's (random stable A, B; H = 16; Q = I, R = 1e-3 I;
boxes that bind on part of the inputs), solved cold once to warm up and then timed. The
solver's own methods are wrapped with timers: ``_step`` (one ADMM iteration, one
(batch, Hm) x (Hm, Hm) float32 GEMM plus element-wise work) and ``_polish_active`` (the
exact float64 solve on a settled active set: a padded principal block gathered per row and
a batched Cholesky factorisation and solve). Prints JSON last: seconds per phase, their
shares of the solve, the ADMM GEMMs' rate and a 2048 x 2048 float32 GEMM's rate on the
same threads, and their ratio.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from mpc_solvers import SIZES, problem

from tkoop.control import LinearMPC
from tkoop.control.box_qp import BoxQP


def timed(totals: dict, name: str, method):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        out = method(*args, **kwargs)
        totals[name] = totals.get(name, 0.0) + time.perf_counter() - start
        return out
    return wrapper


def gemm_rate(threads: int, size: int = 2048, repeats: int = 5) -> float:
    a = torch.randn(size, size)
    a @ a
    start = time.perf_counter()
    for _ in range(repeats):
        a @ a
    return 2 * size ** 3 * repeats / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="go2", choices=sorted(SIZES))
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n, nx, m = SIZES[args.size]
    u_lim = torch.full((m,), 1.0, dtype=torch.float64)
    A, B, z0, x_ref = problem(n, nx, m, args.horizon, args.batch)
    mpc = LinearMPC(A, B, nx, args.horizon, 1.0, 1e-3, 1.0, -u_lim, u_lim)
    q = mpc.condensed.linear_term(z0, x_ref)
    mpc.solver.solve(q)  # warm-up
    totals: dict[str, float] = {}
    originals = {name: getattr(BoxQP, name) for name in ("_step", "_polish_active")}
    try:
        for name, method in originals.items():
            setattr(BoxQP, name, timed(totals, name, method))
        start = time.perf_counter()
        sol = mpc.solver.solve(q)
        total = time.perf_counter() - start
    finally:
        for name, method in originals.items():
            setattr(BoxQP, name, method)
    d = q.shape[1]
    admm_gflops = 2 * args.batch * d * d * sol.iterations / totals["_step"] / 1e9
    reference = gemm_rate(args.threads)
    row = {"benchmark": "qp_phases", "size": args.size, "batch": args.batch, "d": d,
           "threads": args.threads, "iterations": sol.iterations,
           "solved_share": float(sol.solved.float().mean()), "solve_s": total,
           "admm_s": totals["_step"], "polish_s": totals.get("_polish_active", 0.0),
           "admm_share": totals["_step"] / total,
           "polish_share": totals.get("_polish_active", 0.0) / total,
           "admm_gemm_gflops": admm_gflops, "large_gemm_gflops": reference,
           "admm_over_large_gemm": admm_gflops / reference}
    print(json.dumps(row))


if __name__ == "__main__":
    main()
