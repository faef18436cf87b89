"""The two measurements of docs/diagnosis/humanoid-mpc.md on a trained Koopman model.

    python lab/scripts/diagnose_humanoid_mpc.py \\
        --model results/flat-g1/cpu/seed0/runs/incremental/models/T0.pt \\
        --data data/flat-g1/cpu --robots 128

1. The MPC's QPs (Eq. 5, H from the robot spec, Q = 1, R = 1e-3, each reference's own
   action range as the box) on the first ``--robots`` references of R, R-hat starts 20-23
   (warm-started as in tracking), for each solver setting: time, ADMM iterations, the share
   meeting the KKT test.
2. The normalised range of D(0), R and R-hat under the model's normaliser: the largest
   absolute value over every dimension, and the 99th percentile over the dimensions whose
   normaliser std is at most 0.02.

Prints one JSON line last.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import torch

from tkoop.control.policy import KoopmanMPCPolicy
from tkoop.data import TrajectoryDataset
from tkoop.methods import load_model
from tkoop.rl import load_checkpoint
from tkoop.robots import get_robot_spec
from tkoop.robots.loading import load_robot

SOLVERS = {"plain": {"scaling": "none", "eliminate_fixed": False},
           "jacobi": {"scaling": "jacobi", "eliminate_fixed": False},
           "jacobi, eliminated": {"scaling": "jacobi"},
           "plain, eliminated": {"scaling": "none"}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--data", required=True, help="folder with initial/ and references/")
    parser.add_argument("--robots", type=int, default=128)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(load_checkpoint(args.model)).eval()
    data = pathlib.Path(args.data)
    refs = TrajectoryDataset.load(data / "references")
    spec = get_robot_spec(refs.meta.robot)
    robot = load_robot(spec, refs.meta.terrain)
    horizon, n = spec.horizon, args.robots
    tracks = refs.trajectories(torch.arange(n))
    actions = torch.stack([t["action"] for t in tracks])
    lo, hi = actions.amin(1), actions.amax(1)
    solves = {}
    for name, options in SOLVERS.items():
        policy = KoopmanMPCPolicy(model, horizon, torch.as_tensor(robot.u_min),
                                  torch.as_tensor(robot.u_max), Q=1.0, R=1e-3,
                                  solver_options=options)
        solver, rows = policy.mpcs[0].solver, []
        for step in range(args.steps):
            start = torch.stack([t["state_noisy"][20 + step] for t in tracks])
            window = torch.stack([t["state_noisy"][21 + step:21 + step + horizon]
                                  for t in tracks])
            begin = time.perf_counter()
            policy(start, window, lo, hi)
            solution = solver.last_solution
            rows.append({"seconds": time.perf_counter() - begin,
                         "iterations": solution.iterations,
                         "solved_share": float(solution.solved.float().mean())})
        solves[name] = {"condition_number": solver.condition_number, "steps": rows}
        print(json.dumps({name: solves[name]}), flush=True)
    normaliser = model.normalizer
    low = (normaliser.std <= 0.02).nonzero().squeeze(-1)
    initial = TrajectoryDataset.load(data / "initial").rows.get("state")[:200_000]
    ranges = {}
    for name, states in (("D(0)", initial),
                         ("R, step 20", torch.stack([t["state"][20] for t in tracks])),
                         ("R-hat, step 20", torch.stack([t["state_noisy"][20] for t in tracks]))):
        x = normaliser.normalize(states).abs()
        ranges[name] = {"max_abs": float(x.max()),
                        "p99_low_std_dims": float(x[:, low].flatten().quantile(0.99))
                        if low.numel() else None}
    print(json.dumps({"script": "diagnose_humanoid_mpc", "model": args.model,
                      "robots": n, "low_std_dims": low.tolist(), "solves": solves,
                      "normalised_range": ranges}))


if __name__ == "__main__":
    main()
