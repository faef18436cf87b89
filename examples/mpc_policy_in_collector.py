"""The MPC policy (Eq. 5) on your own Koopman model, as the policy of a TorchRL Collector.

    python examples/mpc_policy_in_collector.py --train-steps 300

The pendulum of ``koopman_on_own_data.py`` as a TorchRL env (EnvBase with a ``"state"``
key), a Koopman model trained on its random trajectories, and a reference swing
theta*(t) = 0.8 sin(2 t) fed to the policy by tkoop's ReferenceWindow transform. The
policy reads ``"state"`` and ``"reference"`` and writes ``"action"``; torques are boxed to
[-2, 2].
"""

from __future__ import annotations

import argparse

import torch
from koopman_on_own_data import DT, pendulum_step, simulate_pendulum, train_koopman
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tkoop.control.policy import KoopmanMPCPolicy, as_policy_module
from tkoop.envs.reference import ReferenceWindow


class PendulumEnv(EnvBase):
    """A batch of pendulums: state (theta [rad], omega [rad/s]), action torque."""

    def __init__(self, num_envs: int) -> None:
        super().__init__(batch_size=torch.Size([num_envs]))
        self.observation_spec = Composite(state=Unbounded(shape=(num_envs, 2)),
                                          shape=(num_envs,))
        self.action_spec = Bounded(-2.0, 2.0, shape=(num_envs, 1))
        self.reward_spec = Unbounded(shape=(num_envs, 1))

    def _reset(self, tensordict=None):
        return TensorDict(state=torch.zeros(self.batch_size[0], 2), batch_size=self.batch_size)

    def _step(self, tensordict):
        x = pendulum_step(tensordict["state"], tensordict["action"])
        done = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict(state=x, reward=-x[:, :1].abs(), done=done, terminated=done.clone(),
                          batch_size=self.batch_size)

    def _set_seed(self, seed):
        return seed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-steps", type=int, default=2000)
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    num_envs, horizon = 4, 10
    model = train_koopman(simulate_pendulum(256, 60), steps=args.train_steps)
    t = torch.arange(args.frames // num_envs + horizon + 2) * DT
    theta = 0.8 * torch.sin(2 * t) * torch.linspace(0.5, 1.0, num_envs)[:, None]
    omega = torch.gradient(theta, spacing=DT, dim=1)[0]
    references = torch.stack([theta, omega], -1)  # (N, L, 2)
    env = TransformedEnv(PendulumEnv(num_envs), ReferenceWindow(references, horizon))
    check_env_specs(env)
    policy = as_policy_module(KoopmanMPCPolicy(model, horizon, -2.0 * torch.ones(1),
                                               2.0 * torch.ones(1), Q=1.0, R=1e-2))
    collector = Collector(env, policy, frames_per_batch=args.frames, total_frames=args.frames,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    target = references[:, 1:batch.shape[1] + 1, 0]
    error = (batch["next", "state"][..., 0] - target).abs()
    x, idle = torch.zeros(num_envs, 2), []  # the same pendulum left alone (zero torque)
    for _ in range(batch.shape[1]):
        x = pendulum_step(x, torch.zeros(num_envs, 1))
        idle.append(x[:, 0])
    idle_error = (torch.stack(idle, 1) - target).abs()
    print(f"{batch.numel()} frames; mean |theta - theta*| {float(error.mean()):.3f} rad "
          f"(zero torque: {float(idle_error.mean()):.3f} rad); "
          f"torques in [{float(batch['action'].min()):.2f}, {float(batch['action'].max()):.2f}]")


if __name__ == "__main__":
    main()
