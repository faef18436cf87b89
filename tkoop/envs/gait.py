"""A gait clock for biped walking policies (unitree_rl_gym's H1 / G1 envs; Playground's
feet-phase reward): the sample-efficiency measure the humanoid policies need on 2 cores.

Each robot carries a phase that advances with its episode's control steps,

.. math::

    \\phi_t = (t \\, \\Delta t / T) \\bmod 1, \\qquad
    \\phi^{\\mathrm{left}} = \\phi_t, \\quad \\phi^{\\mathrm{right}} = (\\phi_t + o) \\bmod 1

(T = ``period_s`` 0.8 s, o = ``offset`` 0.5: the legs alternate). A foot should stand while
its phase is below ``stance_share`` (0.55) and swing otherwise. The policy observes
(sin 2 pi phi, cos 2 pi phi), two dims after the usual observation. Two reward terms use it
(:mod:`tkoop.envs.rewards`):

- ``gait_contact``: the number of feet whose contact agrees with the clock (unitree_rl_gym's
  ``contact``, weight 0.18 there);
- ``feet_swing_height_l2``: sum over swinging feet (not in contact) of (z_foot - h)^2 with
  h = ``swing_height`` 0.08 m (their ``feet_swing_height``, weight -20). z_foot is the foot
  body's height above z = 0, so on rough ground (cells of 5-25 mm) it reads a few mm off.

Foot contact and height come from two sensors per foot that :func:`tkoop.robots.load_robot`
adds for the spec's ``feet`` bodies (a contact sensor and a ``framepos``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from tkoop.errors import TkoopConfigError


@dataclass
class GaitConfig:
    period_s: float = 0.8  # [s] one stride (unitree_rl_gym H1 / G1)
    offset: float = 0.5  # the second foot's phase lag (share of a period)
    stance_share: float = 0.55  # phase < this: the foot should be on the ground
    swing_height: float = 0.08  # [m] the swinging foot's target height

    def validate(self) -> None:
        if self.period_s <= 0 or not 0 < self.stance_share < 1 or not 0 <= self.offset < 1:
            raise TkoopConfigError(f"gait: period_s > 0, 0 < stance_share < 1 and 0 <= offset "
                                   f"< 1 are needed, got {self}")


def foot_phases(step_count: torch.Tensor, control_dt: float, cfg: GaitConfig,
                feet: int = 2) -> torch.Tensor:
    """(N, feet) phases in [0, 1): the first foot on the clock, the others each ``offset``
    later."""
    phase = torch.remainder(step_count.double() * control_dt / cfg.period_s, 1.0)
    lags = torch.arange(feet, dtype=torch.float64, device=phase.device) * cfg.offset
    return torch.remainder(phase[:, None] + lags, 1.0).float()


def clock_observation(phases: torch.Tensor) -> torch.Tensor:
    """(N, 2): sin and cos of the first foot's phase (the others follow from the offset)."""
    angle = 2 * math.pi * phases[:, 0]
    return torch.stack([torch.sin(angle), torch.cos(angle)], -1)
