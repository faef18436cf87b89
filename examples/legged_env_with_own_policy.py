"""The batched LeggedEnv with your own TorchRL policy inside a Collector.

    python examples/legged_env_with_own_policy.py --robot go2 --num-envs 64 --frames 3200

Any robot of tkoop (go2, a1, anymal_d, h1, g1) on flat or rough ground, N robots stepped
by one ``mujoco.rollout`` call per control step (50 Hz, PD at 200 Hz). The policy here is
an untrained MLP on the 48-dim walking observation, writing joint targets around the
standing pose u = q0 + 0.25 a: replace it with yours.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector

from tkoop.envs import LeggedEnv


class JointTargets(nn.Module):
    def __init__(self, obs_dim: int, q0: torch.Tensor) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, 64), nn.ELU(), nn.Linear(64, q0.numel()),
                                 nn.Tanh())
        self.register_buffer("q0", q0)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.q0 + 0.25 * self.net(observation)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--terrain", default="flat")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--frames", type=int, default=6400)
    args = parser.parse_args()
    env = LeggedEnv(args.robot, num_envs=args.num_envs, terrain=args.terrain, seed=0)
    q0 = torch.as_tensor(env.robot.spec.default_pose, dtype=torch.float32)
    obs_dim = env.observation_spec["observation"].shape[-1]
    policy = TensorDictModule(JointTargets(obs_dim, q0), in_keys=["observation"],
                              out_keys=["action"])
    collector = Collector(env, policy, frames_per_batch=args.num_envs * 50,
                          total_frames=args.frames, auto_register_policy_transforms=False)
    start, frames, rewards = time.perf_counter(), 0, []
    for batch in collector:
        frames += batch.numel()
        rewards.append(batch["next", "reward"].mean())
    collector.shutdown()
    seconds = time.perf_counter() - start
    print(f"{args.robot}: {frames} frames in {seconds:.1f} s ({frames / seconds:.0f} steps/s), "
          f"mean reward {float(torch.stack(rewards).mean()):.4f}, resets "
          f"{int(batch['next', 'done'].sum())} in the last batch")


if __name__ == "__main__":
    main()
