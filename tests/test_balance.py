"""What lets the MPC see and weigh a fall: the gravity block of the state, D_incre ending at
the first fall, selection on the fall-aware survival, per-block state weights in the
condensed QP and the fall share's Wilson interval."""

from __future__ import annotations

import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tkoop import TkoopConfigError
from tkoop.algorithms import IncrementalConfig, IterationRecord, track_converge_selection
from tkoop.control.condensed import condense
from tkoop.envs import LeggedEnv, LeggedEnvConfig
from tkoop.robots import get_robot_spec
from tkoop.robots.spec import StateLayout
from tkoop.suite import ControlConfig, Suite
from tkoop.tracking import increment_mask, make_tracking_env, run_extras


def _tilted_h1(orientation: str) -> tuple[LeggedEnv, TensorDict, np.ndarray]:
    """H1 reset onto a base rolled 0.4 rad about x and pitched 0.3 rad about y."""
    env = LeggedEnv("h1", num_envs=1, seed=0,
                    config=LeggedEnvConfig(state_orientation=orientation))
    qpos = torch.as_tensor(env.robot.standing_qpos).clone()[None]
    quat = np.zeros(4)
    roll, pitch = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(roll, np.array([1.0, 0, 0]), 0.4)
    mujoco.mju_axisAngle2Quat(pitch, np.array([0, 1.0, 0]), 0.3)
    mujoco.mju_mulQuat(quat, roll, pitch)
    qpos[0, 3:7] = torch.from_numpy(quat)
    qvel = torch.zeros(1, env.robot.model.nv, dtype=torch.float64)
    td = env.reset(TensorDict(qpos=qpos, qvel=qvel, batch_size=[1]), set_state=True)
    return env, td, quat


def test_gravity_block_is_mujocos_world_gravity_in_the_base_frame() -> None:
    env, td, quat = _tilted_h1("gravity")
    sl = env.layout.slices()
    assert env.layout.dim == 2 * 19 + 10 and td["state"].shape == (1, 48)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)  # base -> world
    expected = rot.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(td["state"][0, sl["base_gravity"]].double().numpy(), expected,
                               atol=1e-6)
    # a second method: the z axis of the rolled-then-pitched base, by hand
    up_z = math.cos(0.4) * math.cos(0.3)
    assert float(td["state"][0, sl["base_gravity"]][2]) == pytest.approx(-up_z, abs=1e-6)
    # the other blocks are where the paper's humanoid state has them
    paper, _, _ = _tilted_h1(None)
    keep = [i for i in range(48) if not sl["base_gravity"].start <= i < sl["base_gravity"].stop]
    # torch.equal: the same physics, the orientation block only added
    assert torch.equal(td["state"][0, keep], env.reset(TensorDict(
        qpos=torch.as_tensor(paper.robot.standing_qpos)[None].clone().index_put_(
            (torch.tensor([0]), torch.arange(3, 7)), torch.from_numpy(quat)),
        qvel=torch.zeros(1, paper.robot.model.nv, dtype=torch.float64), batch_size=[1]),
        set_state=True)["state"][0, keep])
    env.close()
    paper.close()


def test_tracking_env_and_layout_carry_the_orientation() -> None:
    env = make_tracking_env("h1", 2, state_orientation="gravity")
    assert env.layout == get_robot_spec("h1").layout("gravity")
    assert env.observation_spec["state"].shape == (2, 48)
    env.close()
    assert StateLayout.from_dict(get_robot_spec("go2").state_layout.to_dict()).orientation == \
        "quat"
    assert StateLayout.from_dict(get_robot_spec("h1").layout("gravity").to_dict()) == \
        get_robot_spec("h1").layout("gravity")
    with pytest.raises(TkoopConfigError, match="orientation"):
        LeggedEnvConfig(state_orientation="euler").validate()


def test_increment_segments_end_at_the_first_fall_plus_the_margin() -> None:
    # three robots, 10 steps, margin 2: (T_sur, fell at step, unstable at step)
    t_sur = torch.tensor([10, 6, 3])
    fallen = torch.tensor([4, 10, 1])  # robot 1 never falls; robot 2 falls before failing
    unstable = torch.tensor([10, 10, 10])
    joint_only = increment_mask(t_sur, fallen, unstable, 10, 2)
    at_fall = increment_mask(t_sur, fallen, unstable, 10, 2, cut_at_fall=True)
    # states 0..10; kept: 0..T_sur + 1 + 2, and with the cut 0..min(that, fallen + 1 + 2)
    assert joint_only.sum(1).tolist() == [11, 6 + 3 + 1, 3 + 3 + 1]
    assert at_fall.sum(1).tolist() == [4 + 3 + 1, 6 + 3 + 1, 1 + 3 + 1]
    assert at_fall[0, :8].all() and not at_fall[0, 8:].any()
    # an unstable restart still ends the data first
    assert increment_mask(t_sur, fallen, torch.tensor([2, 10, 10]), 10, 2,
                          cut_at_fall=True)[0].sum() == 3


def _record(j: int, t_sur: float, with_falls: float) -> IterationRecord:
    return IterationRecord(iteration=j, latent_dim=10 + j, dataset_steps=0, increment_steps=0,
                           train={}, increment_T_sur=t_sur,
                           increment_tracking={"T_sur": t_sur, "T_sur_or_fall": with_falls})


def test_selection_on_the_fall_aware_survival() -> None:
    # T(1) tracks joints best, but its robots fall early; T(2) keeps them up longest
    records = [_record(0, 80.0, 50.0), _record(1, 199.0, 60.0), _record(2, 190.0, 120.0)]
    paper = [r.score("T_sur") for r in records]
    falls = [r.score("T_sur_or_fall") for r in records]
    assert track_converge_selection(paper) == 1  # T(2) does not improve: stops, returns T(1)
    assert track_converge_selection(falls) == 2
    assert _record(0, 80.0, 50.0).score("T_sur_or_fall") == 50.0
    with pytest.raises(TkoopConfigError, match="select_on"):
        IncrementalConfig(select_on="fall").validate()


def test_state_weights_reach_the_condensed_hessian() -> None:
    """H = 2 (C^T Q_bar C + R_bar), built by hand from C_kj = P A^(k-1-j) B."""
    torch.manual_seed(0)
    layout = StateLayout(1, "gravity")  # j, dj, p_z, dp (3), g_b (3), dr (3): n' = 12
    n, m, horizon = 14, 1, 3
    A = torch.randn(n, n, dtype=torch.float64) * 0.3
    B = torch.randn(n, m, dtype=torch.float64)
    weights = layout.weights({"base_gravity": 10.0, "base_height": 5.0}, joints={0: 0.0})
    assert weights == [0.0, 0.0, 5.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
    mpc = condense(A, B, horizon, layout.dim, weights, 1e-3, weights)
    P = torch.eye(layout.dim, n, dtype=torch.float64)
    W = torch.diag(torch.tensor(weights, dtype=torch.float64))
    hessian = 2e-3 * torch.eye(horizon * m, dtype=torch.float64)
    for k in range(1, horizon + 1):  # predicted x_k = P z_k, z_k = ... + sum_j A^(k-1-j) B u_j
        for i in range(k):
            for j in range(k):
                Ci = P @ torch.linalg.matrix_power(A, k - 1 - i) @ B
                Cj = P @ torch.linalg.matrix_power(A, k - 1 - j) @ B
                hessian[i * m:(i + 1) * m, j * m:(j + 1) * m] += 2 * Ci.T @ W @ Cj
    torch.testing.assert_close(mpc.hessian, hessian, rtol=1e-10, atol=1e-10)


def test_control_config_builds_q_from_blocks_and_held_joints() -> None:
    # joint 1 never moves in D(0) (a PD-held joint); joint 0 does
    actions = torch.stack([torch.linspace(-0.5, 0.5, 50), torch.full((50,), 0.2)], -1)
    suite = Suite(initial=SimpleNamespace(rows=TensorDict(action=actions, batch_size=[50])),
                  train_ids=torch.arange(1), held_out=[], normalizer=None, eval_refs=None,
                  increment_refs=None, eps_fail=0.1, robot="h1", terrain="flat",
                  layout=StateLayout(2, "gravity"))
    assert suite.held_joints() == [1]
    control = ControlConfig(Q=2.0, state_weights={"base_gravity": 10.0}, held_joint_weight=0.0)
    assert control.state_cost(suite) == [2.0, 0.0, 2.0, 0.0, 2.0, 2.0, 2.0, 2.0, 20.0, 20.0,
                                         20.0, 2.0, 2.0, 2.0]
    assert ControlConfig().state_cost(suite) == 1.0  # the paper's Q = I
    with pytest.raises(TkoopConfigError, match="blocks"):
        ControlConfig(state_weights={"base_quat": 1.0}).state_cost(suite)


def test_fall_share_wilson_interval_by_hand() -> None:
    steps, n = 200, 40
    fallen = torch.full((n,), steps)
    fallen[:6] = torch.arange(6) * 10  # 6 of 40 fell
    out = run_extras(torch.full((n,), steps), torch.full((n,), steps), fallen, steps)
    p, z = 6 / 40, 1.959964
    centre, half = p + z * z / 80, z * math.sqrt(p * (1 - p) / 40 + z * z / 6400)
    assert out["fall_share"] == pytest.approx(0.15)
    assert out["fall_share_ci"] == pytest.approx([(centre - half) / (1 + z * z / 40),
                                                  (centre + half) / (1 + z * z / 40)])
    # survival counting falls: the fallen robots end at their fall step
    assert out["T_sur_or_fall"] == pytest.approx((34 * 200 + sum(range(0, 60, 10))) / 40)
