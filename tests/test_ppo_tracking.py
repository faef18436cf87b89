"""The ``ppo`` reference row for a gait-clock policy (the bipeds): the tracking env observes
no clock, so :class:`tkoop.tracking.ppo_controller` appends the one the policy had when it
recorded the reference. On the real H1 with its committed 50M-step policy."""

from __future__ import annotations

import pathlib

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tkoop.data.collect import collect_walking_trajectories
from tkoop.errors import TkoopDataError
from tkoop.rl.ppo import load_walking_policy, make_env
from tkoop.tracking import (
    TrackingConfig,
    function_controller,
    make_tracking_env,
    ppo_controller,
    track,
)

POLICY = pathlib.Path(__file__).resolve().parents[1] / "checkpoints" / "ppo" / "flat-h1" / \
    "policy.pt"


def _policy_env(robots: int, episode_steps: int = 200):
    _, blob = load_walking_policy(str(POLICY))
    return make_env(dict(blob["config"]["env"], max_episode_steps=episode_steps),
                    num_envs=robots, seed=3, resample_interval_s=None)


def test_the_appended_clock_is_the_one_the_policy_env_observes() -> None:
    controller = ppo_controller.from_checkpoint(str(POLICY))
    env = _policy_env(2)
    assert controller.gait == env.cfg.gait and controller.control_dt == env.control_dt
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for k in range(45):  # more than one 0.8 s period (40 steps of 20 ms)
            seen = TensorDict(observation=td["observation"][:, :-2],
                              episode_step=torch.full((2,), k), batch_size=[2])
            torch.testing.assert_close(controller.observation(seen), td["observation"])
            td = env.step(td.set("action", controller(seen)))["next"]
    env.close()
    with pytest.raises(TkoopDataError, match="episode_step"):
        controller(TensorDict(observation=torch.zeros(2, 81), batch_size=[2]))


def test_the_policy_with_its_clock_retraces_its_own_references() -> None:
    """From a reference's exact first state (index 0, the reset the policy recorded it from),
    the deterministic policy with the right clock repeats the reference (up to the float32
    state it starts from); half a period off, the legs swing out of phase."""
    env = _policy_env(4)
    actor = load_walking_policy(str(POLICY))[0]
    refs = collect_walking_trajectories(env, actor, 4, 60, exploration="deterministic",
                                        progress=False)
    env.close()
    controller = ppo_controller.from_checkpoint(str(POLICY))
    half = round(controller.gait.period_s / 2 / controller.control_dt)

    def shifted(td: TensorDict) -> torch.Tensor:
        return controller(td.clone().set("episode_step", td["episode_step"] + half))

    cfg = TrackingConfig(steps=50, start_index=0, reference_key="state")
    metrics = {}
    for name, act in (("clock", controller), ("half a period off", function_controller(shifted))):
        tracking_env = make_tracking_env("h1", 4, steps=50)
        metrics[name] = track(tracking_env, act, refs, cfg, eps_fail=0.15,
                              progress=False).metrics
        tracking_env.close()
    assert metrics["clock"]["T_sur"] == 50 and metrics["clock"]["fall_share"] == 0
    assert metrics["clock"]["E_JrPE"] < 1e-4, metrics["clock"]  # 2.6e-6 rad here
    assert metrics["half a period off"]["E_JrPE"] > 1e-2, metrics  # 0.057 rad here
