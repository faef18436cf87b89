"""A scripted trot-like gait on the real Go2: references for tracking tests (no policy)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from tkoop.data.collect import add_reference_noise, collect_walking_trajectories
from tkoop.tracking import make_tracking_env


class Gait(torch.nn.Module):
    def __init__(self, q0: torch.Tensor) -> None:
        super().__init__()
        self.q0 = q0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.q0 + 0.1 * torch.sin(3.0 * observation[:, 12:24].sum(-1, keepdim=True))


def gait_references(noise: float, n: int = 4, length: int = 60) -> TensorDict:
    """``n`` references of ``length`` steps of :class:`Gait`, R-hat with ``noise``."""
    env = make_tracking_env("go2", n, steps=length)
    policy = TensorDictModule(Gait(torch.as_tensor(env.spec.default_pose)),
                              in_keys=["observation"], out_keys=["action"])
    refs = collect_walking_trajectories(env, policy, n, length, exploration="deterministic",
                                        progress=False)
    refs.set("state_noisy", add_reference_noise(refs["state"], noise, seed=7))
    env.close()
    return refs
