"""MuJoCo's physics state of a floating-base robot, split and turned into base kinematics.

One place for the layout of ``mjSTATE_FULLPHYSICS`` rows (time, qpos, qvel, ...) and for the
pure kinematics of the free joint that :class:`tkoop.envs.LeggedEnv` and the tracking
metrics both need. MuJoCo's free-joint conventions: qpos[0:3] world position, qpos[3:7]
quaternion (w, x, y, z) body -> world, qvel[0:3] world-frame linear velocity, qvel[3:6]
body-frame angular velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tkoop.envs import rotations


@dataclass(frozen=True)
class MjStateLayout:
    """Column offsets in a full physics state row: [time, qpos (nq), qvel (nv), ...]."""

    nq: int
    nv: int

    @property
    def qpos(self) -> slice:
        return slice(1, 1 + self.nq)

    @property
    def qvel(self) -> slice:
        return slice(1 + self.nq, 1 + self.nq + self.nv)

    def split(self, state):
        """(..., nstate) -> (qpos (..., nq), qvel (..., nv)); NumPy arrays or tensors (views).

        >>> import numpy as np
        >>> qpos, qvel = MjStateLayout(nq=2, nv=1).split(np.arange(5.0))
        >>> qpos.tolist(), qvel.tolist()
        ([1.0, 2.0], [3.0])
        """
        return state[..., self.qpos], state[..., self.qvel]


@dataclass
class BaseKinematics:
    """(N, ...) NumPy arrays of the floating base."""

    quat: np.ndarray  # (N, 4) unit quaternion (w, x, y, z), body -> world
    rot: np.ndarray  # (N, 3, 3) v_world = rot @ v_body
    lin_vel_w: np.ndarray  # (N, 3) [m/s]
    lin_vel_b: np.ndarray  # (N, 3) [m/s]
    ang_vel_w: np.ndarray  # (N, 3) [rad/s]
    ang_vel_b: np.ndarray  # (N, 3) [rad/s]

    @property
    def gravity_b(self) -> np.ndarray:
        """Projected gravity R^T (0, 0, -1), (N, 3)."""
        return -self.rot[:, 2, :]

    @property
    def yaw(self) -> np.ndarray:
        return np.arctan2(self.rot[:, 1, 0], self.rot[:, 0, 0])

    @property
    def up_z(self) -> np.ndarray:
        """World z of the base z-axis = cos(tilt)."""
        return self.rot[:, 2, 2]


def base_kinematics(qpos: np.ndarray, qvel: np.ndarray) -> BaseKinematics:
    """The base's orientation and velocities in both frames from (N, nq) qpos, (N, nv) qvel."""
    quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=-1, keepdims=True)
    rot = rotations.quat_to_matrix(quat)
    lin_vel_w, ang_vel_b = qvel[:, 0:3], qvel[:, 3:6]
    return BaseKinematics(quat=quat, rot=rot, lin_vel_w=lin_vel_w,
                          lin_vel_b=np.einsum("nji,nj->ni", rot, lin_vel_w),
                          ang_vel_w=np.einsum("nij,nj->ni", rot, ang_vel_b), ang_vel_b=ang_vel_b)
