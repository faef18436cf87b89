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


def yaw_quat(angle: torch.Tensor) -> torch.Tensor:
    """(...,) yaw angles [rad] -> (..., 4) quaternions of a rotation about world z."""
    half = 0.5 * angle
    zero = torch.zeros_like(angle)
    return torch.stack([torch.cos(half), zero, zero, torch.sin(half)], dim=-1)


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi
