"""LeggedEnv: specs, the paper's state read back from MjData, resets, determinism, failures."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch
from conftest import ALL_ROBOTS
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from tkoop import TkoopConfigError, TkoopDataError
from tkoop.envs import LeggedEnv, LeggedEnvConfig


def _hold(env: LeggedEnv) -> torch.Tensor:
    return env.action_spec.zero() + torch.as_tensor(env.spec.default_pose)


@pytest.mark.parametrize("robot,terrain", [(r, "flat") for r in ALL_ROBOTS]
                         + [("go2", "rough"), ("g1", "rough")])
def test_check_env_specs(robot: str, terrain: str) -> None:
    env = LeggedEnv(robot, num_envs=3, terrain=terrain, seed=1)
    check_env_specs(env, seed=1)
    env.close()


def _mjdata_from(env: LeggedEnv, mj_state: torch.Tensor) -> mujoco.MjData:
    data = mujoco.MjData(env.robot.model)
    mujoco.mj_setState(env.robot.model, data, mj_state.numpy(),
                       mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(env.robot.model, data)
    return data


@pytest.mark.parametrize("robot", ALL_ROBOTS)
def test_state_entries_are_the_mujoco_quantities(robot: str) -> None:
    """x_t read back from MjData: joints from qpos/qvel, root from xpos/xquat and
    mj_objectVelocity (world orientation), base-frame observation from the local one."""
    env = LeggedEnv(robot, num_envs=2, seed=0)
    td = env.reset()
    for _ in range(15):  # moving, so that velocities are non-trivial
        td = env.step(td.set("action", env.action_spec.rand()))["next"]
    layout, model = env.layout, env.robot.model
    assert td["state"].shape == (2, layout.dim)
    sl = layout.slices()
    for i in range(2):
        data = _mjdata_from(env, td["mj_state"][i])
        x = td["state"][i].double().numpy()
        base = env.robot.base_body_id
        vel_world, vel_local = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, base, vel_world, 0)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, base, vel_local, 1)
        tol = dict(rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(x[sl["joint_pos"]], data.qpos[env.robot.qpos_adr], **tol)
        np.testing.assert_allclose(x[sl["joint_vel"]], data.qvel[env.robot.dof_adr], **tol)
        np.testing.assert_allclose(x[sl["base_height"]], data.xpos[base][2:], **tol)
        np.testing.assert_allclose(x[sl["base_lin_vel"]], vel_world[3:], **tol)
        np.testing.assert_allclose(x[sl["base_ang_vel"]], vel_world[:3], **tol)
        if layout.with_orientation:
            np.testing.assert_allclose(x[sl["base_quat"]], data.xquat[base], **tol)
        obs = td["observation"][i].double().numpy()
        gravity_b = data.xmat[base].reshape(3, 3).T @ np.array([0, 0, -1.0])
        np.testing.assert_allclose(obs[0:3], vel_local[3:], **tol)
        np.testing.assert_allclose(obs[3:6], vel_local[:3], **tol)
        np.testing.assert_allclose(obs[6:9], gravity_b, **tol)
    env.close()


def test_same_seed_same_actions_same_trajectory() -> None:
    runs = []
    for _ in range(2):
        env = LeggedEnv("go2", num_envs=4, seed=7)
        torch.manual_seed(0)
        runs.append(env.rollout(30, break_when_any_done=False))
        env.close()
    assert torch.equal(runs[0]["next", "state"], runs[1]["next", "state"])
    assert torch.equal(runs[0]["command"], runs[1]["command"])


def test_mj_state_replays_a_run_exactly() -> None:
    env = LeggedEnv("go2", num_envs=3, seed=2)
    torch.manual_seed(1)
    run = env.rollout(20, break_when_any_done=False)
    start = run[:, 5]
    td = env.reset(TensorDict(mj_state=start["mj_state"], command=start["command"],
                              batch_size=[3]), set_state=True)
    env._last_action = run[:, 4]["action"].clone()
    for t in range(5, 20):
        td = env.step(td.set("action", run[:, t]["action"]))["next"]
        assert torch.equal(td["state"], run[:, t]["next", "state"])
    env.close()


@pytest.mark.parametrize("robot", ALL_ROBOTS)
def test_every_robot_stands_for_5_s_holding_its_default_pose(robot: str) -> None:
    env = LeggedEnv(robot, num_envs=2, seed=0)
    td = env.reset()
    z_index = env.layout.slices()["base_height"].start
    z0 = td["state"][:, z_index].clone()
    for _ in range(250):  # 250 x 20 ms = 5 s
        td = env.step(td.set("action", _hold(env)))["next"]
        assert not td["done"].any()
        assert ((td["state"][:, z_index] - z0).abs() <= 0.1 * z0).all()
    env.close()


@pytest.mark.parametrize("robot", ["h1_isaaclab", "g1_isaaclab"])
def test_humanoids_under_isaaclab_gains_fall_on_the_pd_alone(robot: str) -> None:
    """The reason the default humanoid specs carry stiff servos: at IsaacLab's gains (ankle
    kp 20) the default pose is not held open loop, so a walking policy must balance the
    robot (``stands_on_pd=False``)."""
    env = LeggedEnv(robot, num_envs=2, seed=0)
    td = env.reset()
    fell = torch.zeros(2, dtype=torch.bool)
    for _ in range(250):  # 5 s
        td = env.step(td.set("action", _hold(env)))["next"]
        fell |= td["terminated"].reshape(-1)
        if fell.all():
            break
    assert fell.all()
    env.close()


def test_partial_reset_leaves_the_others_alone() -> None:
    env = LeggedEnv("go2", num_envs=3, seed=0)
    td = env.reset()
    for _ in range(10):
        td = env.step(td.set("action", env.action_spec.rand()))["next"]
    before, physics_before = td["state"].clone(), env._phys.copy()
    mask = torch.tensor([[False], [True], [False]])
    out = env.reset(td.clone().set("_reset", mask))  # as TorchRL's auto-reset calls it
    assert torch.equal(out["state"][[0, 2]], before[[0, 2]])
    np.testing.assert_array_equal(env._phys[[0, 2]], physics_before[[0, 2]])
    assert not torch.equal(out["state"][1], before[1])
    assert (out["state"][1, 12:24] == 0).all()  # fresh episode: joints at rest
    env.close()


def test_yawed_reset_keeps_the_settled_tilt() -> None:
    """A fresh episode is the standing state turned about world z: same height, same tilt."""
    env = LeggedEnv("go2", num_envs=8, seed=3)
    td = env.reset()
    sl = env.layout.slices()
    quat = td["state"][:, sl["base_quat"]].double()
    up_z = 1 - 2 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
    q0 = env.robot.standing_qpos[3:7]
    np.testing.assert_allclose(up_z, 1 - 2 * (q0[1] ** 2 + q0[2] ** 2), atol=1e-6)
    td = env.step(td.set("action", _hold(env)))["next"]
    assert (td["state"][:, sl["base_lin_vel"]].norm(dim=-1) < 0.02).all()  # no kick
    env.close()


def test_reset_onto_a_given_state_and_command() -> None:
    env = LeggedEnv("go2", num_envs=2, seed=0)
    qpos = torch.as_tensor(env.robot.standing_qpos).repeat(2, 1)
    qpos[:, 0:3] = torch.tensor([[1.0, 2.0, 0.25], [-1.0, 0.5, 0.3]], dtype=qpos.dtype)
    qpos[1, 3:7] = torch.tensor([2.0, 0.0, 0.0, 0.0])  # not unit: renormalised
    qvel = torch.zeros(2, env.robot.model.nv, dtype=torch.float64)
    qvel[:, 0] = 0.5
    command = torch.tensor([[0.4, 0.1, 1.0], [0.0, 0.0, -1.0]])
    td = env.reset(TensorDict(qpos=qpos, qvel=qvel, command=command, batch_size=[2]),
                   set_state=True)
    sl = env.layout.slices()
    np.testing.assert_allclose(td["state"][:, sl["base_height"]].squeeze(-1), [0.25, 0.3])
    np.testing.assert_allclose(td["state"][:, sl["base_lin_vel"]][:, 0], [0.5, 0.5])
    np.testing.assert_allclose(td["state"][1, sl["base_quat"]], [1.0, 0, 0, 0])
    np.testing.assert_allclose(td["command"][:, [0, 1, 3]], command)
    env.close()


def test_heading_command_gives_the_isaaclab_yaw_rate() -> None:
    """w_z = clip(0.5 wrap(heading - yaw), -1, 1)."""
    env = LeggedEnv("go2", num_envs=3, seed=0)
    qpos = torch.as_tensor(env.robot.standing_qpos).repeat(3, 1)
    yaws = torch.tensor([0.0, 0.5, 3.0], dtype=torch.float64)
    qpos[:, 3:7] = torch.stack([torch.cos(yaws / 2), 0 * yaws, 0 * yaws, torch.sin(yaws / 2)], -1)
    headings = torch.tensor([1.0, 0.0, -3.0])
    td = env.reset(TensorDict(qpos=qpos, qvel=torch.zeros(3, env.robot.model.nv),
                              command=torch.stack([torch.zeros(3), torch.zeros(3), headings], -1),
                              batch_size=[3]), set_state=True)
    # by hand: 0.5 (1 - 0) = 0.5; 0.5 (0 - 0.5) = -0.25; wrap(-6) = -6 + 2 pi -> 0.5 * 0.283
    expected = [0.5, -0.25, 0.5 * (-6.0 + 2 * math.pi)]
    np.testing.assert_allclose(td["command"][:, 2], expected, atol=1e-5)
    np.testing.assert_allclose(td["observation"][:, 9:12], td["command"][:, :3])
    env.close()


def test_reward_is_the_weighted_sum_of_its_logged_terms() -> None:
    cfg = LeggedEnvConfig()
    cfg.reward.clip_nonnegative = False
    env = LeggedEnv("go2", num_envs=4, seed=0, config=cfg)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", env.action_spec.rand()))
        nxt = td["next"]
        total = sum(w * nxt["reward_terms", k] for k, w in cfg.reward.weights.items())
        torch.testing.assert_close(nxt["reward"], total * 0.02)
        td = nxt
    env.close()
    # standing still with a zero command: lin-vel tracking exp(-|0 - v|^2/0.25) ~ 1
    env = LeggedEnv("go2", num_envs=2, seed=0)
    td = env.reset(TensorDict(command=torch.zeros(2, 3), batch_size=[2]), set_state=True)
    td = env.step(td.set("action", _hold(env)))["next"]
    assert (td["reward_terms", "track_lin_vel_xy_exp"] > 0.99).all()
    assert (td["reward_terms", "flat_orientation_l2"] < 0.02).all()
    env.close()


def test_reward_terms_by_hand_from_mujoco() -> None:
    """Four reward terms recomputed from the MuJoCo state with MuJoCo's own quaternion
    routines (not the env's NumPy kinematics) and from the actions applied."""
    import mujoco
    import numpy as np

    env = LeggedEnv("go2", num_envs=3, seed=1)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    low, high = torch.as_tensor(env.robot.u_min), torch.as_tensor(env.robot.u_max)
    previous = td["state"][:, :12].clone()  # reset: the last action is the held pose
    nq = env.robot.model.nq
    for _ in range(3):
        action = (low + (high - low) * (0.3 + 0.4 * torch.rand(3, 12, generator=g))).float()
        td = env.step(td.set("action", action))["next"]
        mj = td["mj_state"].double().numpy()
        for i in range(3):
            qpos, qvel = mj[i, 1:1 + nq], mj[i, 1 + nq:]
            conj = np.zeros(4)
            mujoco.mju_negQuat(conj, qpos[3:7] / np.linalg.norm(qpos[3:7]))
            v_body, gravity = np.zeros(3), np.zeros(3)
            mujoco.mju_rotVecQuat(v_body, qvel[0:3], conj)  # world -> body
            mujoco.mju_rotVecQuat(gravity, np.array([0.0, 0.0, -1.0]), conj)
            joints = qpos[env.robot.qpos_adr]
            by_hand = {
                "lin_vel_z_l2": v_body[2] ** 2,
                "flat_orientation_l2": gravity[0] ** 2 + gravity[1] ** 2,
                "pose_deviation_l2": float(((joints - env.spec.default_pose) ** 2).sum()),
                "action_rate_l2": float(((action[i] - previous[i]).double() ** 2).sum()),
            }
            for name, value in by_hand.items():
                assert float(td["reward_terms", name][i]) == pytest.approx(value, rel=1e-4,
                                                                           abs=1e-6), name
        previous = action
    env.close()


def test_falls_terminate_and_time_limits_truncate() -> None:
    cfg = LeggedEnvConfig(max_episode_steps=3)
    env = LeggedEnv("go2", num_envs=2, seed=0, config=cfg)
    qpos = torch.as_tensor(env.robot.standing_qpos).repeat(2, 1)
    qpos[1, 2] = 0.5
    qpos[1, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0])  # upside down, 0.5 m up
    td = env.reset(TensorDict(qpos=qpos, qvel=torch.zeros(2, env.robot.model.nv),
                              batch_size=[2]), set_state=True)
    td = env.step(td.set("action", _hold(env)))["next"]
    assert td["terminated"].squeeze(-1).tolist() == [False, True]
    for _ in range(2):
        td = env.step(td.set("action", _hold(env)))["next"]
    assert td["truncated"].all() and td["done"].all()
    env.close()


def test_a_diverging_robot_is_reset_and_counted_while_the_others_go_on() -> None:
    env = LeggedEnv("go2", num_envs=3, seed=0)
    td = env.reset()
    qvel = torch.zeros(3, env.robot.model.nv, dtype=torch.float64)
    qvel[1, 6:] = 1e4  # joints spinning at 1e4 rad/s: the simulation is gone
    td = env.reset(TensorDict(qpos=torch.as_tensor(env.robot.standing_qpos).repeat(3, 1),
                              qvel=qvel, batch_size=[3]), set_state=True)
    td = env.step(td.set("action", _hold(env)))["next"]
    assert td["terminated"].squeeze(-1).tolist() == [False, True, False]
    assert env.unstable_resets == 1
    assert torch.isfinite(td["state"]).all()
    assert td["state"][1, 12:24].abs().max() == 0  # back on a fresh standing state
    assert torch.isfinite(td["observation"]).all()
    terms = torch.cat([v for v in td["reward_terms"].values()], -1)
    assert td["reward"][1].item() == 0.0 and terms[1].abs().max() == 0  # earns nothing
    assert terms[[0, 2]].abs().sum() > 0 and torch.isfinite(terms).all()
    # the next step starts from the fresh state: finite, and its joint speeds from rest
    td = env.step(td.set("action", _hold(env)))["next"]
    assert torch.isfinite(td["state"]).all() and not td["terminated"][1].item()
    env.close()


def test_bad_input_gets_a_clear_error() -> None:
    env = LeggedEnv("go2", num_envs=2)
    td = env.reset()
    with pytest.raises(TkoopConfigError, match=r"action must have shape \(2, 12\)"):
        env.step(td.set("action", torch.zeros(2, 11)))
    with pytest.raises(TkoopDataError, match="NaN"):
        env.step(td.set("action", torch.full((2, 12), float("nan"))))
    bad = torch.as_tensor(env.robot.standing_qpos).repeat(2, 1)
    bad[0, 7] = float("nan")
    with pytest.raises(TkoopDataError, match="NaN"):
        env.reset(TensorDict(qpos=bad, qvel=torch.zeros(2, 18), batch_size=[2]), set_state=True)
    with pytest.raises(TkoopDataError, match="19/18 columns"):
        env.reset(TensorDict(qpos=bad[:, :10], qvel=torch.zeros(2, 18), batch_size=[2]),
                  set_state=True)
    env.close()
    with pytest.raises(TkoopConfigError, match="unknown reward terms"):
        cfg = LeggedEnvConfig()
        cfg.reward.weights["feet_air_time"] = 1.0
        LeggedEnv("go2", config=cfg)
    with pytest.raises(TkoopConfigError, match="num_envs"):
        LeggedEnv("go2", num_envs=0)


def test_collector_over_the_batched_env() -> None:
    env = LeggedEnv("go2", num_envs=4, seed=0)
    collector = Collector(env, None, frames_per_batch=40, total_frames=80)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    assert batches[0].batch_size == torch.Size([4, 10])
    assert ("collector", "traj_ids") in batches[0].keys(True)
    assert torch.equal(batches[0]["next", "state"][:, :-1], batches[0]["state"][:, 1:])
