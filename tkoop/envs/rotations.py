"""Quaternion helpers (MuJoCo convention: q = (w, x, y, z), body -> world)."""

from __future__ import annotations

import math

import numpy as np
import torch


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions -> (N, 3, 3) rotation matrices R, v_world = R v_body."""
    w, x, y, z = q.T
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(-1, 3, 3)


def yaw_times(angle: np.ndarray, q: np.ndarray) -> np.ndarray:
    """q_z(angle) * q: (N,) yaw angles [rad] applied about world z to (N, 4) quaternions."""
    c, s = np.cos(0.5 * angle), np.sin(0.5 * angle)
    w, x, y, z = q.T
    return np.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], -1)


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi
