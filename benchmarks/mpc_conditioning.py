"""The box-QP solver on a humanoid-like MPC: inputs of very different strength and PD-held
joints, solved plain and Jacobi-scaled, with and without eliminating the fixed inputs,
against cvxpy + Clarabel.

    python benchmarks/mpc_conditioning.py                 # Flat-G1 sizes, batch 128
    python benchmarks/mpc_conditioning.py --batch 32 --cvx-rows 2

Problem: Flat-G1's sizes (n = 222, n' = 53, m = 23, H = 16), Q = I, R = 1e-3 I, F = Q, a
random stable A, and B's columns scaled to the column norms of the committed Flat-G1 T(0)
(``results/flat-g1/cpu/seed0``, measured in session 24: hips about 11, knees 0.1, ankle
rolls 0.05), which condition the Hessian near 1e7. Each row's box: the 12 leg inputs
within a random range of width 0.2-0.6 rad, the 11 arm and waist inputs a point (the
reference's own range of a PD-held joint), as in the reproduction's ``bounds: reference``.
Each solve is cold (no warm start). Deviation: max |u - u_clarabel| / (box width) on the
leg inputs of the rows Clarabel solved. ``ratio``: time per QP of the former solver
(plain, no elimination) over the humanoid configs' (Jacobi-scaled, eliminated). JSON last.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from tkoop.control import LinearMPC, solve_mpc

# Flat-G1 T(0)'s column norms of B (legs: left then right hip pitch/roll/yaw, knee, ankle
# pitch/roll; then waist yaw and the two arms' shoulder pitch/roll/yaw, elbow, wrist roll)
G1_B_NORMS = [11.234, 9.183, 7.703, 0.098, 1.746, 0.05, 11.437, 9.243, 7.569, 0.123, 1.703,
              0.054, 4.849, 1.778, 1.763, 4.749, 1.573, 4.195, 1.823, 1.86, 5.288, 1.639,
              4.334]
LEGS = 12
CONFIGS = {"plain": dict(scaling="none", eliminate_fixed=False),
           "plain, eliminated": dict(scaling="none"),
           "jacobi": dict(scaling="jacobi", eliminate_fixed=False),
           "jacobi, eliminated": dict(scaling="jacobi")}


def humanoid_problem(batch: int, horizon: int, seed: int = 0):
    n, nx, m = 222, 53, len(G1_B_NORMS)
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=g, dtype=torch.float64))
    A = q @ torch.diag(torch.rand(n, generator=g, dtype=torch.float64) * 0.3 + 0.69) @ q.T
    B = torch.randn(n, m, generator=g, dtype=torch.float64)
    B = B / B.norm(dim=0) * torch.tensor(G1_B_NORMS, dtype=torch.float64)
    z0 = torch.randn(batch, n, generator=g, dtype=torch.float64)
    x_ref = torch.randn(batch, horizon, nx, generator=g, dtype=torch.float64)
    centre = 0.3 * torch.randn(batch, m, generator=g, dtype=torch.float64)
    half = 0.1 + 0.2 * torch.rand(batch, m, generator=g, dtype=torch.float64)
    half[:, LEGS:] = 0.0  # PD-held joints: a point box
    return A, B, nx, z0, x_ref, centre - half, centre + half


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--cvx-rows", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    A, B, nx, z0, x_ref, lo, hi = humanoid_problem(args.batch, args.horizon)
    wide = 10 * torch.ones(B.shape[1], dtype=torch.float64)
    rows, plans = [], {}
    for name, options in CONFIGS.items():
        mpc = LinearMPC(A, B, nx, args.horizon, 1.0, 1e-3, 1.0, -wide, wide, **options)
        start = time.perf_counter()
        plans[name] = mpc.solve(z0, x_ref, u_min=lo, u_max=hi)
        seconds = time.perf_counter() - start
        solution = mpc.solver.last_solution
        rows.append({"solver": name, "seconds_per_qp": seconds / args.batch,
                     "iterations": solution.iterations,
                     "solved_share": float(solution.solved.float().mean()),
                     "condition_number": mpc.solver.condition_number})
        print(json.dumps(rows[-1]), flush=True)
    k = min(args.cvx_rows, args.batch)
    # the reference: Eq. 5's cvxpy definition by Clarabel, one row (its own box) a problem
    reference = torch.cat([solve_mpc(A, B, z0[b:b + 1], x_ref[b:b + 1], 1.0, 1e-3, 1.0, lo[b],
                                     hi[b], backend="cvxpy") for b in range(k)])
    width = (hi - lo)[:k, None, :LEGS]
    for row in rows:
        plan = plans[row["solver"]][:k]
        row["deviation_vs_clarabel"] = float(((plan - reference)[..., :LEGS].abs()
                                              / width).max())
    old, new = rows[0]["seconds_per_qp"], rows[-1]["seconds_per_qp"]
    print(json.dumps({"benchmark": "mpc_conditioning", "batch": args.batch,
                      "horizon": args.horizon, "rows": rows, "ratio": old / new}))


if __name__ == "__main__":
    main()
