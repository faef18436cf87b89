"""Tracking metrics of Appendix E.4 and the survival time T_sur.

For robot trajectories of T steps (T = 200 in the paper, 50 Hz) against their references:

.. math::

    E_{JrPE} = \\frac{1}{T J} \\sum_t \\|j_t - j^*_t\\|_1, \\quad
    E_{JrVE}, E_{JrAE} \\text{ likewise on } \\dot j, \\ddot j, \\quad
    E_{RPE} = \\frac{1}{3T} \\sum_t \\|p_t - p^*_t\\|_1, \\quad
    E_{ROE} = \\frac{1}{4T} \\sum_t \\|r_t - r^*_t\\|_1, \\quad
    E_{RLVE}, E_{RAVE} \\text{ on } \\dot p, \\dot r

Joint accelerations are finite differences of the joint velocities over one control
period (the first step takes the second's). Quaternions are sign-aligned (q and -q are one
rotation) before the difference. A robot fails at the first step whose per-step joint
position error (1/J) ||j_t - j*_t||_1 exceeds eps_fail (Table 4); T_sur counts the steps
before that (T when it never fails).

How failures enter the averages: each robot's errors are averaged over the steps it
survived (at least its first step), then over robots, so that a robot lying on the
ground does not add hundreds of steps of meaningless error; T_sur carries the failures.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tkoop.errors import TkoopDataError

METRICS = ("E_JrPE", "E_JrVE", "E_JrAE", "E_RPE", "E_ROE", "E_RLVE", "E_RAVE")


@dataclass
class TrackingTrajectories:
    """(N, T, .) tensors of one side (measured or reference)."""

    joint_pos: torch.Tensor  # (N, T, J) [rad]
    joint_vel: torch.Tensor  # (N, T, J) [rad/s]
    root_pos: torch.Tensor  # (N, T, 3) world [m]
    root_quat: torch.Tensor  # (N, T, 4) (w, x, y, z)
    root_lin_vel: torch.Tensor  # (N, T, 3) world [m/s]
    root_ang_vel: torch.Tensor  # (N, T, 3) world [rad/s]

    def joint_acc(self, dt: float) -> torch.Tensor:
        acc = (self.joint_vel[:, 1:] - self.joint_vel[:, :-1]) / dt
        return torch.cat([acc[:, :1], acc], 1)


def survival_steps(joint_error: torch.Tensor, eps_fail: float) -> torch.Tensor:
    """(N, T) per-step mean joint position error -> (N,) steps before the first failure.

    >>> import torch
    >>> error = torch.tensor([[0.01, 0.02, 0.03], [0.01, 0.20, 0.01]])
    >>> survival_steps(error, eps_fail=0.16).tolist()   # robot 1 fails at its 2nd step
    [3, 1]
    """
    failed = joint_error > eps_fail
    horizon = joint_error.shape[1]
    first = torch.where(failed.any(1), failed.float().argmax(1), torch.full_like(
        failed[:, 0], horizon, dtype=torch.long))
    return first


def tracking_metrics(measured: TrackingTrajectories, reference: TrackingTrajectories,
                     eps_fail: float, dt: float = 0.02) -> dict[str, float | torch.Tensor]:
    """The seven errors and T_sur, averaged over robots; per-robot values under ``per_robot``."""
    if measured.joint_pos.shape != reference.joint_pos.shape:
        raise TkoopDataError(f"measured {tuple(measured.joint_pos.shape)} and reference "
                             f"{tuple(reference.joint_pos.shape)} joint trajectories differ")
    ref_quat = reference.root_quat
    sign = torch.where((measured.root_quat * ref_quat).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    per_step = {
        "E_JrPE": (measured.joint_pos - reference.joint_pos).abs().mean(-1),
        "E_JrVE": (measured.joint_vel - reference.joint_vel).abs().mean(-1),
        "E_JrAE": (measured.joint_acc(dt) - reference.joint_acc(dt)).abs().mean(-1),
        "E_RPE": (measured.root_pos - reference.root_pos).abs().mean(-1),
        "E_ROE": (sign * measured.root_quat - ref_quat).abs().mean(-1),
        "E_RLVE": (measured.root_lin_vel - reference.root_lin_vel).abs().mean(-1),
        "E_RAVE": (measured.root_ang_vel - reference.root_ang_vel).abs().mean(-1),
    }
    t_sur = survival_steps(per_step["E_JrPE"], eps_fail)
    steps = torch.arange(per_step["E_JrPE"].shape[1])
    alive = (steps[None] < t_sur[:, None].clamp_min(1)).float()  # (N, T)
    per_robot = {k: (v * alive).sum(1) / alive.sum(1) for k, v in per_step.items()}
    out: dict = {k: float(v.mean()) for k, v in per_robot.items()}
    out["T_sur"] = float(t_sur.float().mean())
    out["full_length_rate"] = float((t_sur == per_step["E_JrPE"].shape[1]).float().mean())
    out["per_robot"] = {**per_robot, "T_sur": t_sur}
    return out
