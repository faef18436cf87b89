"""The paper's tracking metrics (Appendix E.4) on your own trajectories.

    python examples/tracking_metrics.py

Any robot, any source (a motion-capture clip, another simulator): give measured and
reference joint positions and velocities, root positions, quaternions (w, x, y, z) and
velocities as [N, T, .] tensors; get E_JrPE ... E_RAVE and T_sur with a failure threshold.
Here: a 4-joint sine gait and a copy of it that drifts away after step 60 on one robot.
"""

from __future__ import annotations

import math

import torch

from tkoop.metrics import TrackingTrajectories, tracking_metrics


def trajectories(drift: torch.Tensor, steps: int = 200, dt: float = 0.02
                 ) -> TrackingTrajectories:
    t = torch.arange(steps, dtype=torch.float64) * dt
    phase = 2 * math.pi * 1.5 * t[None, :, None] + torch.arange(4)[None, None] * math.pi / 2
    joint_pos = 0.3 * torch.sin(phase) + drift[:, :, None]
    joint_vel = torch.gradient(joint_pos, spacing=dt, dim=1)[0]
    n = drift.shape[0]
    root_pos = torch.zeros(n, steps, 3, dtype=torch.float64)
    root_pos[..., 0] = 0.5 * t  # walking forward at 0.5 m/s
    root_pos[..., 2] = 0.3
    quat = torch.zeros(n, steps, 4, dtype=torch.float64)
    quat[..., 0] = 1.0
    lin_vel = torch.gradient(root_pos, spacing=dt, dim=1)[0]
    return TrackingTrajectories(joint_pos, joint_vel, root_pos, quat, lin_vel,
                                torch.zeros(n, steps, 3, dtype=torch.float64))


def main() -> None:
    steps = 200
    drift = torch.zeros(2, steps, dtype=torch.float64)
    drift[1, 60:] = torch.linspace(0, 0.5, steps - 60, dtype=torch.float64)  # robot 1 drifts
    measured, reference = trajectories(drift), trajectories(torch.zeros_like(drift))
    metrics = tracking_metrics(measured, reference, eps_fail=0.16, dt=0.02)
    print({k: round(float(v), 4) for k, v in metrics.summary.items() if not k.endswith("_ci")})
    print("T_sur per robot:", metrics.per_robot["T_sur"].tolist())


if __name__ == "__main__":
    main()
