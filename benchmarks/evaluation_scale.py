"""How the tracking evaluation's cost grows with robots N, latent size n and horizon H.

    python benchmarks/evaluation_scale.py \\
        --model results/flat-go2/cpu/seed0/runs/incremental/models/T0.pt \\
        --references data/flat-go2/cpu/references            # a trained T(0), real R
    python benchmarks/evaluation_scale.py --robots 8 16 --steps 3   # quick, no files

Each setting runs :func:`tkoop.tracking.track` (the MuJoCo step of the whole batch, the
batched MPC of Eq. 5 and the metrics) for ``--steps`` control steps on the first references
of R, tiled to N, and reports the wall time per control step and per robot step. Sweeps, one
variable at a time from (N = ``--robots[0]``, the model's n, H = 16): N in ``--robots``
(default 512, 1024, 3000: the paper tracks 3000 references), n in (n, n + 100, n + 200) by
Algorithm 1's lifting (``KoopmanModel.lift``), H in (8, 16, 24). The reference of each sweep
is its first setting: ``ratio`` is time per robot step (N), or per control step (n, H),
relative to it. Without ``--model`` an untrained Go2-sized Koopman model is used and the
references are collected by the committed walking policy (timing only). The paper-scale
projection: 3000 references x 200 steps x 3 protocols at the measured rate. JSON last;
``--plot out.png`` also draws the three sweeps (``--replot log`` redraws a saved run's JSON).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import torch

from tkoop.data import TrajectoryDataset
from tkoop.data.collect import add_reference_noise, collect_walking_trajectories
from tkoop.methods import load_model
from tkoop.models import KoopmanModel
from tkoop.rl import load_checkpoint
from tkoop.rl.ppo import load_walking_policy, make_env
from tkoop.tracking import (
    TrackingConfig,
    make_tracking_env,
    model_controller,
    references_tensor,
    track,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]


def references(path: str | None, count: int, length: int):
    if path:
        refs = TrajectoryDataset.load(path)
        return references_tensor(refs.trajectories(torch.arange(min(count,
                                                                    refs.num_trajectories))))
    actor, blob = load_walking_policy(str(ROOT / "checkpoints/ppo/flat-go2/policy.pt"))
    env = make_env(dict(blob["config"]["env"], num_envs=count, max_episode_steps=length + 10),
                   seed=0, resample_interval_s=None)
    run = collect_walking_trajectories(env, actor, count, length, exploration="deterministic",
                                       progress=False)
    env.close()
    run.set("state_noisy", add_reference_noise(run["state"]))
    return run


def seconds_per_step(model, refs, robots: int, horizon: int, steps: int) -> float:
    tiled = refs[torch.arange(robots) % refs.shape[0]]
    env = make_tracking_env("go2", robots, steps=steps)
    controller = model_controller("incremental", model, torch.as_tensor(env.robot.u_min),
                                  torch.as_tensor(env.robot.u_max), horizon, Q=1.0, R=1e-3)
    start = time.perf_counter()
    track(env, controller, tiled, TrackingConfig(steps=steps, horizon=horizon), eps_fail=0.16,
          progress=False)
    env.close()
    return (time.perf_counter() - start) / steps


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, (sweep, label) in zip(axes, (("robots", "robots N"), ("n", "latent size n"),
                                          ("H", "horizon H"))):
        base = rows[0]
        points = sorted([base] + [r for r in rows if r["sweep"] == sweep and r is not base],
                        key=lambda r: r["robots" if sweep == "robots" else sweep])
        xs = [r["robots" if sweep == "robots" else sweep] for r in points]
        ax.plot(xs, [1e3 * r["s_per_control_step"] for r in points], "o-")
        ax.set_xlabel(label)
        ax.set_ylabel("ms per control step (all robots)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    fig.suptitle("Tracking evaluation cost (tkoop.tracking.track: MuJoCo step + batched MPC)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="a trained Koopman checkpoint")
    parser.add_argument("--references", default=None, help="a references dataset folder")
    parser.add_argument("--robots", nargs="+", type=int, default=[512, 1024, 3000])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--plot", default=None, help="write the sweeps to this PNG")
    parser.add_argument("--replot", default=None, help="a saved run's output: plot it only")
    args = parser.parse_args()
    if args.replot:
        lines = pathlib.Path(args.replot).read_text().strip().splitlines()
        plot(json.loads(lines[-1])["rows"], args.plot or "evaluation_scale.png")
        return
    torch.set_num_threads(args.threads)
    if args.model:
        model = load_model(load_checkpoint(args.model))
    else:
        model = KoopmanModel(35, 12, 384, hidden=256, blocks=3)
    model.eval()
    refs = references(args.references, min(max(args.robots), 1024), 20 + args.steps + 25)
    n0, base = model.latent_dim, args.robots[0]
    rows = []

    def measure(sweep: str, value: int, m: KoopmanModel, robots: int, horizon: int) -> None:
        t = seconds_per_step(m, refs, robots, horizon, args.steps)
        rows.append({"sweep": sweep, "value": value, "robots": robots, "n": m.latent_dim,
                     "H": horizon, "s_per_control_step": t, "s_per_robot_step": t / robots})
        print(json.dumps(rows[-1]), flush=True)

    for robots in args.robots:
        measure("robots", robots, model, robots, 16)
    for extra in (100, 200):
        measure("n", n0 + extra, model.lift(extra), base, 16)
    for horizon in (8, 24):
        measure("H", horizon, model, base, horizon)
    for r in rows:  # every sweep starts from rows[0]: the base N, the model's n, H = 16
        key = "s_per_robot_step" if r["sweep"] == "robots" else "s_per_control_step"
        r["ratio"] = round(r[key] / rows[0][key], 3)
    if args.plot:
        plot(rows, args.plot)
    largest = max(rows[:len(args.robots)], key=lambda r: r["robots"])
    paper_h = 3000 * 200 * 3 * largest["s_per_robot_step"] / 3600
    print(json.dumps({"benchmark": "evaluation_scale", "threads": args.threads,
                      "model": args.model or "untrained go2 n 384", "rows": rows,
                      "paper_evaluation_hours_3000x200x3": round(paper_h, 2),
                      "rate_at_largest_robots": round(1 / largest["s_per_robot_step"], 1)}))


if __name__ == "__main__":
    main()
