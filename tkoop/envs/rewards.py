"""Named reward terms for velocity tracking (each returns (N,) per control step).

The env multiplies each term by its weight (:class:`RewardConfig`), sums, scales
by the control period dt and, optionally, clips the total at zero (legged_gym's
``only_positive_rewards``). Every term is also written, unweighted, under
``("reward_terms", name)`` so that a logger can show it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from tkoop.envs.gait import GaitConfig


@dataclass
class RewardInputs:
    """What the terms see; base-frame quantities are marked ``_b``. Shapes (N, .)."""

    lin_vel_b: torch.Tensor  # (N, 3) [m/s]
    ang_vel_b: torch.Tensor  # (N, 3) [rad/s]
    projected_gravity: torch.Tensor  # (N, 3) unit gravity direction in the base frame
    command_b: torch.Tensor  # (N, 3) (v_x, v_y, w_z) asked for
    joint_pos: torch.Tensor  # (N, J) [rad]
    joint_vel: torch.Tensor  # (N, J) [rad/s]
    joint_acc: torch.Tensor  # (N, J) [rad/s^2], finite difference over one control step
    torque: torch.Tensor  # (N, J) [N m], actuator force at the last substep
    action: torch.Tensor  # (N, J) joint targets [rad]
    last_action: torch.Tensor  # (N, J)
    default_pose: torch.Tensor  # (J,)
    sigma_sq: float
    foot_contact: torch.Tensor | None = None  # (N, F) bool, with the gait clock only
    foot_height: torch.Tensor | None = None  # (N, F) [m] world z of the foot bodies
    foot_phase: torch.Tensor | None = None  # (N, F) in [0, 1) (tkoop.envs.gait)
    gait: GaitConfig | None = None


def track_lin_vel_xy_exp(s: RewardInputs) -> torch.Tensor:
    """exp(-||v_cmd,xy - v_xy||^2 / sigma^2), base frame."""
    err = (s.command_b[:, :2] - s.lin_vel_b[:, :2]).square().sum(-1)
    return torch.exp(-err / s.sigma_sq)


def track_ang_vel_z_exp(s: RewardInputs) -> torch.Tensor:
    """exp(-(w_cmd - w_z)^2 / sigma^2)."""
    return torch.exp(-(s.command_b[:, 2] - s.ang_vel_b[:, 2]).square() / s.sigma_sq)


def lin_vel_z_l2(s: RewardInputs) -> torch.Tensor:
    return s.lin_vel_b[:, 2].square()


def ang_vel_xy_l2(s: RewardInputs) -> torch.Tensor:
    return s.ang_vel_b[:, :2].square().sum(-1)


def flat_orientation_l2(s: RewardInputs) -> torch.Tensor:
    """||g_xy||^2 of the projected gravity: 0 when the base is level."""
    return s.projected_gravity[:, :2].square().sum(-1)


def dof_torques_l2(s: RewardInputs) -> torch.Tensor:
    return s.torque.square().sum(-1)


def dof_acc_l2(s: RewardInputs) -> torch.Tensor:
    return s.joint_acc.square().sum(-1)


def action_rate_l2(s: RewardInputs) -> torch.Tensor:
    return (s.action - s.last_action).square().sum(-1)


def pose_deviation_l2(s: RewardInputs) -> torch.Tensor:
    return (s.joint_pos - s.default_pose).square().sum(-1)


def gait_contact(s: RewardInputs) -> torch.Tensor:
    """Feet whose contact agrees with the clock: stance (phase < stance_share) on the
    ground, swing in the air (unitree_rl_gym's ``contact``)."""
    stance = s.foot_phase < s.gait.stance_share
    return (s.foot_contact == stance).float().sum(-1)


def feet_swing_height_l2(s: RewardInputs) -> torch.Tensor:
    """sum over feet in the air of (z_foot - swing_height)^2 [m^2] (unitree_rl_gym)."""
    error = (s.foot_height - s.gait.swing_height).square()
    return (error * (~s.foot_contact).float()).sum(-1)


REWARD_TERMS: dict[str, Callable[[RewardInputs], torch.Tensor]] = {
    f.__name__: f for f in (track_lin_vel_xy_exp, track_ang_vel_z_exp, lin_vel_z_l2,
                            ang_vel_xy_l2, flat_orientation_l2, dof_torques_l2, dof_acc_l2,
                            action_rate_l2, pose_deviation_l2, gait_contact,
                            feet_swing_height_l2)
}
GAIT_TERMS = ("gait_contact", "feet_swing_height_l2")  # need LeggedEnvConfig.gait
