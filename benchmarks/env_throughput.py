"""LeggedEnv control steps/s against raw ``mujoco.rollout`` on the same robot, batch and substeps.

    python benchmarks/env_throughput.py --robot go2 --num-envs 256 --steps 25 --repeats 16

Both sides hold the default pose as joint target from the same standing state, on the
same thread pool. They run in alternating chunks and each side's rate is the median over
its chunks, because a shared 2-core machine drifts by tens of percent within a minute.
The last line printed is JSON: both rates and ``ratio = tkoop / raw`` (target >= 0.85).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from tkoop.envs import LeggedEnv


class RawRollout:
    """Bare physics: one ``Rollout.rollout`` call per control step, preallocated outputs,
    the env's own thread pool and MjData (the floor any env built on it can reach)."""

    def __init__(self, env: LeggedEnv) -> None:
        n, dec = env.num_envs, env.cfg.decimation
        self.env, self.dec = env, dec
        self.state = np.repeat(env._template[None], n, 0)
        hold = np.asarray(env.spec.default_pose, dtype=np.float64)[None, None]
        self.control = np.ascontiguousarray(np.repeat(hold, n, 0).repeat(dec, 1))
        self.out_state = np.zeros((n, dec, self.state.shape[1]))
        self.out_sens = np.zeros((n, dec, env.robot.model.nsensordata))
        self.models = [env.robot.model] * n

    def rate(self, steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            self.env._pool.rollout(self.models, self.env._datas, self.state, self.control,
                                   nstep=self.dec, state=self.out_state,
                                   sensordata=self.out_sens, skip_checks=True)
            self.state[:] = self.out_state[:, -1]
        return self.env.num_envs * steps / (time.perf_counter() - start)


class EnvLoop:
    """LeggedEnv.step (TorchRL step with every output key and the reward terms)."""

    def __init__(self, env: LeggedEnv) -> None:
        self.env = env
        self.td = env.reset()
        self.hold = env.action_spec.zero() + torch.as_tensor(env.spec.default_pose)

    def rate(self, steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            self.td = self.env.step(self.td.set("action", self.hold))["next"]
        return self.env.num_envs * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=25, help="control steps per chunk")
    parser.add_argument("--repeats", type=int, default=16, help="chunks per side")
    args = parser.parse_args()
    env = LeggedEnv(args.robot, num_envs=args.num_envs)
    raw_side, env_side = RawRollout(env), EnvLoop(env)
    raw_side.rate(10), env_side.rate(10)  # warm-up
    raw, ours = [], []
    for _ in range(args.repeats):  # short interleaved chunks: machine noise hits both sides
        raw.append(raw_side.rate(args.steps))
        ours.append(env_side.rate(args.steps))
    threads = len(env._datas)
    env.close()
    result = {
        "benchmark": "env_throughput", "robot": args.robot, "num_envs": args.num_envs,
        "substeps": env.cfg.decimation, "threads": threads, "steps": args.steps,
        "repeats": args.repeats,
        "raw_rollout_steps_per_s": float(np.median(raw)),
        "legged_env_steps_per_s": float(np.median(ours)),
        "ratio": float(np.median(ours) / np.median(raw)),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
