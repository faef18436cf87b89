"""Foundation demo: N Go2 robots hold their standing pose; prints throughput.

    python -m tkoop.demo --robot go2 --num-envs 256 --steps 250
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tqdm import tqdm

from tkoop.envs import LeggedEnv


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--terrain", default="flat")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=250, help="control steps (50 Hz)")
    args = parser.parse_args(argv)

    env = LeggedEnv(args.robot, num_envs=args.num_envs, terrain=args.terrain)
    td = env.reset()
    hold = env.action_spec.zero() + torch.as_tensor(env.spec.default_pose)  # u = q0
    z_index = 2 * env.spec.num_joints  # p^z in the state layout
    z_start = td["state"][:, z_index].clone()
    falls = 0
    start = time.perf_counter()
    for _ in tqdm(range(args.steps), desc=f"{args.robot} x{args.num_envs} standing", unit="step"):
        td = env.step(td.set("action", hold))["next"]
        falls += int(td["terminated"].sum())
    wall = time.perf_counter() - start
    z_end = td["state"][:, z_index]
    result = {
        "robot": args.robot, "terrain": args.terrain, "num_envs": args.num_envs,
        "control_steps": args.steps, "sim_seconds": args.steps * env.control_dt,
        "env_steps_per_s": args.num_envs * args.steps / wall,
        "realtime_factor": args.num_envs * args.steps * env.control_dt / wall,
        "base_height_start_m": float(z_start.mean()), "base_height_end_m": float(z_end.mean()),
        "falls": falls,
    }
    env.close()
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
