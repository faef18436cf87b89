"""The command curriculum (tkoop.rl.curriculum): its schedule, and the env's commands."""

from __future__ import annotations

import pytest

from tkoop.envs import CommandConfig
from tkoop.errors import TkoopConfigError
from tkoop.rl.curriculum import CommandCurriculum
from tkoop.rl.ppo import make_env


def test_the_share_widens_only_after_good_tracking_and_stops_at_the_final_range() -> None:
    final = CommandConfig(lin_vel_x=(-1.0, 1.0), lin_vel_y=(-0.5, 0.5))
    c = CommandCurriculum(final, start=0.3, step=0.25, threshold=0.8)
    assert c.commands().lin_vel_x == pytest.approx((-0.3, 0.3))
    assert c.commands().lin_vel_y == pytest.approx((-0.15, 0.15))
    assert c.commands().ang_vel_z == final.ang_vel_z and c.commands().heading == final.heading
    widened = [c.update(r) for r in (0.5, 0.81, 0.8, 0.9, 0.95, 0.99)]
    assert widened == [False, True, False, True, True, False]
    assert c.share == 1.0 and c.commands().lin_vel_x == pytest.approx((-1.0, 1.0))
    other = CommandCurriculum(final)
    other.load_state_dict(c.state_dict())
    assert other.share == 1.0
    for bad in ({"start": 0.0}, {"step": 1.5}, {"threshold": 1.0}):
        with pytest.raises(TkoopConfigError, match="command curriculum"):
            CommandCurriculum(final, **bad)


def test_the_env_draws_its_commands_from_the_current_range() -> None:
    """256 Go2 robots: at share 0.3 every drawn v_x lies within +-0.3 m/s and v_y within
    +-0.15 (the draws spread over most of it); widened to 1, they spread over +-1."""
    env = make_env({"robot": "go2", "num_envs": 256, "command": {"standing_fraction": 0.0}})
    c = CommandCurriculum(env.cfg.commands, start=0.3)
    c.apply(env)
    command = env.reset()["command"]
    assert float(command[:, 0].abs().max()) <= 0.3 and float(command[:, 0].abs().max()) > 0.28
    assert float(command[:, 1].abs().max()) <= 0.15
    c.share = 1.0
    c.apply(env)
    command = env.reset()["command"]
    assert float(command[:, 0].abs().max()) > 0.9
    env.close()
