"""Tracking metrics of Appendix E.4 on hand-made trajectories with known answers."""

from __future__ import annotations

import pytest
import torch

from tkoop.metrics import TrackingTrajectories, survival_steps, tracking_metrics

N, T, J = 3, 10, 4


def _zeros() -> TrackingTrajectories:
    quat = torch.zeros(N, T, 4)
    quat[..., 0] = 1.0
    return TrackingTrajectories(torch.zeros(N, T, J), torch.zeros(N, T, J), torch.zeros(N, T, 3),
                                quat, torch.zeros(N, T, 3), torch.zeros(N, T, 3))


def test_constant_offsets_give_their_size() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_pos += 0.05
    meas.joint_vel[:, :, 0] = 0.4  # one joint of four: mean 0.1
    meas.root_pos[..., 2] = 0.3  # one axis of three: 0.1
    meas.root_lin_vel[..., :] = 0.2
    meas.root_ang_vel[..., 1] = 0.6
    out = tracking_metrics(meas, ref, eps_fail=0.16)
    assert out["E_JrPE"] == pytest.approx(0.05)
    assert out["E_JrVE"] == pytest.approx(0.1)
    assert out["E_JrAE"] == pytest.approx(0.0)  # constant velocity offset: same acceleration
    assert out["E_RPE"] == pytest.approx(0.1)
    assert out["E_RLVE"] == pytest.approx(0.2)
    assert out["E_RAVE"] == pytest.approx(0.2)
    assert out["T_sur"] == T and out["full_length_rate"] == 1.0


def test_acceleration_is_the_finite_difference_of_velocity() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_vel[:] = torch.arange(T, dtype=torch.float32)[None, :, None] * 0.02  # 1 rad/s^2
    out = tracking_metrics(meas, ref, eps_fail=1.0, dt=0.02)
    assert out["E_JrAE"] == pytest.approx(1.0)


def test_quaternion_sign_does_not_count() -> None:
    ref, meas = _zeros(), _zeros()
    meas.root_quat = -meas.root_quat  # the same rotation
    assert tracking_metrics(meas, ref, 0.1)["E_ROE"] == pytest.approx(0.0)
    half = torch.tensor([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: |(0,1,0,0)-(1,0,0,0)| / 4
    meas.root_quat = half.expand(N, T, 4).clone()
    assert tracking_metrics(meas, ref, 0.1)["E_ROE"] == pytest.approx(0.5)


def test_survival_and_averages_stop_at_the_failure() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_pos[0, 6:] = 1.0  # robot 0 fails at step 6
    meas.joint_pos[1, 0:] = 0.5  # robot 1 fails at once: T_sur 0, its first step still counts
    meas.joint_pos[2] = 0.1  # robot 2 never fails
    out = tracking_metrics(meas, ref, eps_fail=0.16)
    assert out["per_robot"]["T_sur"].tolist() == [6, 0, T]
    assert out["T_sur"] == pytest.approx((6 + 0 + T) / 3)
    # robot 0: steps 0..5 error 0; robot 1: first step 0.5; robot 2: 0.1
    assert out["per_robot"]["E_JrPE"].tolist() == pytest.approx([0.0, 0.5, 0.1])
    assert out["full_length_rate"] == pytest.approx(1 / 3)
    assert survival_steps(torch.tensor([[0.1, 0.2, 0.1]]), 0.15).tolist() == [1]
