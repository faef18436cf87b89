"""A command curriculum for the walking policies: the velocity range starts narrow and widens
as the policy learns to track it (legged_gym's ``update_command_curriculum``; mjlab's
``commands_vel``), one of the sample-efficiency measures in docs/references.md, "Sample
efficiency on CPU".

The commanded v_x and v_y are drawn from ``share`` x the configured ranges (the final ones,
``env.command``). After each PPO iteration, when the batch's mean velocity-tracking term
exp(-||v*_xy - v_xy||^2 / 0.25) (unweighted, in [0, 1]) exceeds ``threshold``, the share
grows by ``step``, up to 1:

.. math::

    s_{k+1} = \\min(1, s_k + \\Delta s) \\quad \\text{if} \\quad
    \\bar r_{\\mathrm{track}} > \\tau, \\qquad s_0 = s_{\\mathrm{start}}

legged_gym widens v_x by 0.5 m/s at a tracking reward above 0.8 of its maximum; here the
step is a share of the final range, so one setting serves every robot. The yaw-rate range
is left as configured (the heading controller clips it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from tkoop.envs.config import CommandConfig
from tkoop.errors import TkoopConfigError


@dataclass
class CommandCurriculum:
    """The share of the final velocity ranges in use; see the module doc."""

    final: CommandConfig
    start: float = 0.3
    step: float = 0.1
    threshold: float = 0.8
    share: float | None = None  # None: ``start``

    def __post_init__(self) -> None:
        if not (0 < self.start <= 1 and 0 < self.step <= 1 and 0 < self.threshold < 1):
            raise TkoopConfigError(f"command curriculum: 0 < start <= 1, 0 < step <= 1 and "
                                   f"0 < threshold < 1 are needed, got start {self.start}, "
                                   f"step {self.step}, threshold {self.threshold}")
        if self.share is None:
            self.share = self.start

    def commands(self) -> CommandConfig:
        """The command config to sample from now."""
        scale = lambda r: (r[0] * self.share, r[1] * self.share)
        return replace(self.final, lin_vel_x=scale(self.final.lin_vel_x),
                       lin_vel_y=scale(self.final.lin_vel_y))

    def update(self, tracking: float) -> bool:
        """One iteration's mean tracking term; True when the range widened."""
        if tracking > self.threshold and self.share < 1.0:
            self.share = min(1.0, self.share + self.step)
            return True
        return False

    def apply(self, env) -> None:
        """Sets ``env``'s command ranges (read at each resample) to the current ones."""
        env.cfg.commands = self.commands()

    def state_dict(self) -> dict:
        return {"share": self.share}

    def load_state_dict(self, state: dict) -> None:
        self.share = float(state["share"])
