"""The gait clock (tkoop.envs.gait) on the real H1: its observation, its phases, the foot
sensors, and the two reward terms recomputed by hand."""

from __future__ import annotations

import math

import pytest
import torch

from tkoop import TkoopConfigError
from tkoop.envs import LeggedEnv, LeggedEnvConfig
from tkoop.envs.gait import GaitConfig, foot_phases

WEIGHTS = {"gait_contact": 1.0, "feet_swing_height_l2": -1.0}


def _h1(robots: int = 4, gait: GaitConfig | None = None) -> LeggedEnv:
    cfg = LeggedEnvConfig(gait=gait or GaitConfig())
    cfg.reward.weights = dict(WEIGHTS)
    cfg.reward.clip_nonnegative = False
    return LeggedEnv("h1", num_envs=robots, seed=0, config=cfg)


def test_phases_alternate_and_wrap() -> None:
    cfg = GaitConfig(period_s=0.8, offset=0.5)
    steps = torch.tensor([0, 10, 20, 39, 40])
    phases = foot_phases(steps, 0.02, cfg)
    torch.testing.assert_close(phases[:, 0], torch.tensor([0.0, 0.25, 0.5, 0.975, 0.0]))
    torch.testing.assert_close(phases[:, 1], torch.tensor([0.5, 0.75, 0.0, 0.475, 0.5]))


def test_clock_observation_foot_sensors_and_rewards_by_hand() -> None:
    env = _h1()
    plain = LeggedEnv("h1", num_envs=4, seed=0)
    td = env.reset()
    assert td["observation"].shape[-1] == plain.reset()["observation"].shape[-1] + 2
    plain.close()
    # the first decision is at phase 0: (sin, cos) = (0, 1)
    torch.testing.assert_close(td["observation"][:, -2:], torch.tensor([[0.0, 1.0]] * 4))
    q0 = torch.tensor(env.spec.default_pose).expand(4, -1)
    for k in range(1, 31):
        td = env.step(td.set("action", q0.clone()))["next"]
        angle = 2 * math.pi * k * env.control_dt / 0.8
        torch.testing.assert_close(td["observation"][:, -2:],
                                   torch.tensor([[math.sin(angle), math.cos(angle)]] * 4),
                                   atol=1e-5, rtol=0)
    # standing on the PD: both feet on the ground, ankles a few cm above it
    contact, height = env._cache["foot_contact"], env._cache["foot_height"]
    assert contact.all()
    assert ((height > 0.02) & (height < 0.15)).all(), height
    # step 31 (the one just taken was k = 30): first foot at phase 0.75 (swing), the other
    # at 0.25 (stance): one foot agrees with the clock; no swinging foot is in the air
    phases = foot_phases(torch.full((4,), 30), env.control_dt, GaitConfig())
    assert torch.allclose(phases[0], torch.tensor([0.75, 0.25]))
    terms = td["reward_terms"]
    torch.testing.assert_close(terms["gait_contact"], torch.ones(4, 1))
    torch.testing.assert_close(terms["feet_swing_height_l2"], torch.zeros(4, 1))
    torch.testing.assert_close(td["reward"], env.control_dt * torch.ones(4, 1))
    env.close()


def test_a_lifted_foot_pays_its_swing_height_error() -> None:
    from tensordict import TensorDict

    env = _h1(robots=1)
    td = env.reset()
    qpos, qvel = (torch.as_tensor(a).clone() for a in env._mj.split(td["mj_state"].numpy()))
    qpos[:, 2] += 0.5  # the whole robot 0.5 m up: both feet in the air
    td = env.reset(TensorDict(qpos=qpos, qvel=torch.zeros_like(qvel), command=td["command"],
                              batch_size=[1]), set_state=True)
    q0 = torch.tensor(env.spec.default_pose)[None]
    td = env.step(td.set("action", q0))["next"]
    contact, height = env._cache["foot_contact"], env._cache["foot_height"]
    assert not contact.any() and (height > 0.3).all()
    expected = (height - 0.08).square().sum(-1)
    torch.testing.assert_close(td["reward_terms"]["feet_swing_height_l2"][:, 0], expected)
    # step 0: phases 0 and 0.5, both below stance_share 0.55 (the double-support share):
    # both feet should stand, both are in the air, none agrees
    torch.testing.assert_close(td["reward_terms"]["gait_contact"], torch.zeros(1, 1))
    env.close()


def test_bad_gait_settings_are_refused() -> None:
    cfg = LeggedEnvConfig()
    cfg.reward.weights = dict(WEIGHTS)
    with pytest.raises(TkoopConfigError, match="need the gait clock"):
        LeggedEnv("h1", num_envs=1, config=cfg)
    with pytest.raises(TkoopConfigError, match="feet of go2"):
        LeggedEnv("go2", num_envs=1, config=LeggedEnvConfig(gait=GaitConfig()))
    with pytest.raises(TkoopConfigError, match="stance_share"):
        LeggedEnv("h1", num_envs=1, config=LeggedEnvConfig(gait=GaitConfig(stance_share=1.5)))
