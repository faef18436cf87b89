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
position error (1/J) ||j_t - j*_t||_1 exceeds eps_fail (Table 4), or at the step given in
``failed_at`` (e.g. a simulation that went unstable); T_sur counts the steps before that
(T when it never fails).

How failures enter the averages. By default the paper's definition: each robot's errors
are averaged over all T steps (1/(T J) sum over t), so a robot keeps being measured after
it fails. The survived-steps average, each robot's errors over the steps before its
failure (at least its first step), is reported beside it as ``<metric>_survived``.

Confidence intervals: :func:`summarize` gives, for each metric, the mean over robots and a
95 % percentile-bootstrap interval of that mean (``<metric>_ci`` = [low, high]; 2000
resamples of the robots, seeded, so the interval is reproducible).
"""

from __future__ import annotations

import math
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


@dataclass
class TrackingMetrics:
    """``summary``: floats (means over robots) and ``*_ci`` intervals; ``per_robot``: (N,)
    tensors of the same metrics (what :func:`summarize` pools or bootstraps)."""

    summary: dict
    per_robot: dict[str, torch.Tensor]

    def __getitem__(self, key: str):
        return self.summary[key]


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


def _resample_index(n: int, resamples: int, seed: int) -> torch.Tensor:
    """(resamples, n) indices of the robots drawn with replacement, seeded."""
    return torch.randint(n, (resamples, n), generator=torch.Generator().manual_seed(seed))


def _percentile_interval(values: torch.Tensor, index: torch.Tensor, level: float) -> list[float]:
    return _central_quantiles(values.double().reshape(-1)[index].mean(1), level)


def _central_quantiles(statistics: torch.Tensor, level: float) -> list[float]:
    """[low, high]: the (1 - level)/2 and (1 + level)/2 quantiles of bootstrap statistics."""
    tail = (1 - level) / 2
    low, high = torch.quantile(statistics, torch.tensor([tail, 1 - tail], dtype=torch.float64))
    return [float(low), float(high)]


def first_fall(root_pos: torch.Tensor, root_quat: torch.Tensor, fall_height: float,
               max_tilt_deg: float = 60.0) -> torch.Tensor:
    """(N, T, 3) root positions and (N, T, 4) quaternions (w, x, y, z) -> (N,) the first
    step at which the base is below ``fall_height`` [m] or its z axis tilts more than
    ``max_tilt_deg`` from the vertical (T: never). The paper's T_sur counts joint errors
    only: a robot lying on its back whose joints still follow their targets survives it.

    >>> import torch
    >>> pos = torch.tensor([[[0, 0, 0.3]] * 3, [[0, 0, 0.3], [0, 0, 0.1], [0, 0, 0.3]]])
    >>> upright = torch.tensor([1.0, 0, 0, 0]).expand(2, 3, 4)
    >>> first_fall(pos, upright, fall_height=0.15).tolist()   # robot 1 drops at step 1
    [3, 1]
    >>> on_back = torch.tensor([0.0, 1, 0, 0]).expand(2, 3, 4)   # 180 deg about x
    >>> first_fall(pos, on_back, fall_height=0.15).tolist()
    [0, 0]
    """
    up_z = 1.0 - 2.0 * (root_quat[..., 1] ** 2 + root_quat[..., 2] ** 2)
    fallen = (root_pos[..., 2] < fall_height) | (up_z < math.cos(math.radians(max_tilt_deg)))
    horizon = fallen.shape[1]
    return torch.where(fallen.any(1), fallen.float().argmax(1),
                       torch.full(fallen.shape[:1], horizon, dtype=torch.long))


def bootstrap_ci(values: torch.Tensor, level: float = 0.95, resamples: int = 2000,
                 seed: int = 0) -> list[float]:
    """Percentile-bootstrap interval [low, high] of the mean of ``values`` (N,).

    >>> import torch
    >>> low, high = bootstrap_ci(torch.arange(100.0))
    >>> bool(low < 49.5 < high), round(high - low)     # about 2 x 1.96 x 29 / sqrt(100)
    (True, 11)
    """
    if values.numel() == 0:
        return [float("nan"), float("nan")]
    return _percentile_interval(values, _resample_index(values.numel(), resamples, seed), level)


def ratio_bootstrap_ci(numerators: torch.Tensor, denominators: torch.Tensor,
                       level: float = 0.95, resamples: int = 2000, seed: int = 0) -> list[float]:
    """Percentile-bootstrap interval of the pooled ratio sum_i a_i / sum_i b_i, resampling
    the units i (robots) with replacement: the interval of a mean over robot-steps when
    robots contribute different numbers of steps b_i (e.g. an error summed until a fall).
    Equal ``denominators`` give :func:`bootstrap_ci` of a_i / b.

    >>> import torch
    >>> a, b = torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([1.0, 1.0, 2.0, 2.0])
    >>> low, high = ratio_bootstrap_ci(a, b)
    >>> bool(low <= float(a.sum() / b.sum()) <= high)
    True
    """
    if numerators.shape != denominators.shape or numerators.dim() != 1:
        raise ValueError(f"numerators {tuple(numerators.shape)} and denominators "
                         f"{tuple(denominators.shape)} must be the same (N,) shape")
    if numerators.numel() == 0:
        return [float("nan"), float("nan")]
    index = _resample_index(numerators.numel(), resamples, seed)
    num, den = numerators.double()[index].sum(1), denominators.double()[index].sum(1)
    return _central_quantiles(num / den.clamp_min(torch.finfo(torch.float64).tiny), level)


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> list[float]:
    """Wilson score interval [low, high] of a binomial proportion p = k / n (95 % for the
    default z): (p + z^2/2n -/+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n). Unlike p -/+ z
    sqrt(p(1-p)/n) it stays inside [0, 1] and is not empty at p = 0 or 1.

    >>> [round(v, 4) for v in wilson_interval(256, 256)]   # low = n / (n + z^2)
    [0.9852, 1.0]
    """
    if trials <= 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes ({successes}) <= trials ({trials}), trials > 0")
    p, n = successes / trials, trials
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    # low <= p <= high exactly, also where rounding would put p = 1 outside (1 - 1e-16)
    return [min(p, max(0.0, (centre - half) / scale)), max(p, min(1.0, (centre + half) / scale))]


def summarize(per_robot: dict[str, torch.Tensor], ci: bool = True, seed: int = 0,
              resamples: int = 2000) -> dict:
    """Means over robots of every per-robot metric, with ``<metric>_ci`` intervals (one
    resampling of the robots shared by all metrics, as :func:`bootstrap_ci` draws it)."""
    out: dict = {}
    n = len(next(iter(per_robot.values()))) if per_robot else 0
    index = _resample_index(n, resamples, seed) if ci and n else None
    for key, values in per_robot.items():
        out[key] = float(values.double().mean())
        if ci:
            out[f"{key}_ci"] = (_percentile_interval(values, index, 0.95) if index is not None
                                else [float("nan"), float("nan")])
    return out


def tracking_metrics(measured: TrackingTrajectories, reference: TrackingTrajectories,
                     eps_fail: float, dt: float = 0.02, failed_at: torch.Tensor | None = None,
                     ci: bool = True) -> TrackingMetrics:
    """The seven errors (all-steps and survived-steps averages), T_sur and the share of
    full-length runs, per robot and summarised over robots (see the module doc)."""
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
    horizon = per_step["E_JrPE"].shape[1]
    t_sur = survival_steps(per_step["E_JrPE"], eps_fail)
    if failed_at is not None:
        t_sur = torch.minimum(t_sur, torch.as_tensor(failed_at, dtype=torch.long))
    steps = torch.arange(horizon)
    alive = (steps[None] < t_sur[:, None].clamp_min(1)).double()  # (N, T)
    per_robot: dict[str, torch.Tensor] = {k: v.double().mean(1) for k, v in per_step.items()}
    per_robot.update({f"{k}_survived": (v.double() * alive).sum(1) / alive.sum(1)
                      for k, v in per_step.items()})
    per_robot["T_sur"] = t_sur.double()
    per_robot["full_length_rate"] = (t_sur == horizon).double()
    summary = summarize(per_robot, ci=ci)
    return TrackingMetrics(summary=summary, per_robot={**per_robot, "T_sur": t_sur})
