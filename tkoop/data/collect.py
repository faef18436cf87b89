"""Collecting the paper's datasets with a walking policy (Appendix E.2).

- :func:`collect_walking_trajectories`: N robots from the standing state, each with a
  random command (heading, v_x, v_y) held for the whole trajectory, run by the policy
  for ``length`` steps with TorchRL's ``env.rollout``; trajectories in which the robot
  fell are discarded (D(0) and R keep only non-falling episodes, as the authors'
  ``initial_data_generator.py`` does).
- :func:`add_reference_noise`: R-hat = R + U(-0.05, 0.05) on every state entry
  (Section 4.3), seeded.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from tkoop.envs import LeggedEnv
from tkoop.errors import TkoopDataError

ROW_KEYS = ("state", "action", "command", "mj_state")


@torch.no_grad()
def collect_walking_trajectories(env: LeggedEnv, policy: Callable, num_trajectories: int,
                                 length: int, *, exploration: str = "random",
                                 max_rounds: int = 1000, progress: bool = True) -> TensorDict:
    """``[num_trajectories, length + 1]`` rows (x_0..x_L with the action taken at each).

    ``exploration`` is ``"random"`` (the policy's own Gaussian, more diverse data) or
    ``"deterministic"`` (its mean). Commands must hold for an episode
    (``resample_interval_s=None``) and episodes must not time out inside ``length``.
    """
    if env.cfg.commands.resample_interval_s is not None:
        raise TkoopDataError("collect with commands held per trajectory: build the env with "
                             "CommandConfig(resample_interval_s=None)")
    if env.cfg.max_episode_steps <= length:
        raise TkoopDataError(f"max_episode_steps ({env.cfg.max_episode_steps}) must exceed the "
                             f"trajectory length ({length})")
    mode = {"random": ExplorationType.RANDOM,
            "deterministic": ExplorationType.DETERMINISTIC}[exploration]
    kept: list[TensorDict] = []
    have = 0
    bar = tqdm(total=num_trajectories, desc=f"collect {env.spec.name}", unit="traj",
               disable=not progress)
    for _ in range(max_rounds):
        with set_exploration_type(mode):
            run = env.rollout(length + 1, policy=policy, break_when_any_done=False)
        fell = run["next", "terminated"].any(dim=1).squeeze(-1)
        good = run[~fell].select(*ROW_KEYS)
        kept.append(good)
        have += good.batch_size[0]
        bar.update(min(good.batch_size[0], num_trajectories - bar.n))
        if have >= num_trajectories:
            break
    bar.close()
    if have < num_trajectories:
        raise TkoopDataError(f"only {have} of {num_trajectories} trajectories did not fall after "
                             f"{max_rounds} rounds: the policy does not walk; retrain it")
    return torch.cat(kept, 0)[:num_trajectories]


def add_reference_noise(states: torch.Tensor, amplitude: float = 0.05,
                        seed: int = 0) -> torch.Tensor:
    """R-hat: ``states + U(-amplitude, amplitude)`` on every entry (Section 4.3)."""
    generator = torch.Generator().manual_seed(seed)
    noise = torch.rand(states.shape, generator=generator, dtype=torch.float64) * 2 - 1
    return (states.double() + amplitude * noise).to(states.dtype)
