"""Typed configuration of :class:`tkoop.envs.LeggedEnv` (dataclasses, hydra-friendly)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tkoop.envs.gait import GaitConfig
from tkoop.errors import TkoopConfigError


@dataclass
class CommandConfig:
    """The paper's "Walk" command (Section 4.1, Appendix E.2).

    A command is (v_x, v_y, heading): v_x along the heading direction, v_y
    perpendicular to it [m/s], heading in the world frame [rad]. As in IsaacLab's
    ``UniformVelocityCommandCfg`` with ``heading_command=True``, the yaw rate the
    robot is asked for is ``w_z = clip(heading_stiffness * wrap(heading - yaw), w_z range)``.
    With ``heading_command=False`` the yaw rate is sampled directly from ``ang_vel_z``.
    """

    lin_vel_x: tuple[float, float] = (-1.0, 1.0)  # [m/s]
    lin_vel_y: tuple[float, float] = (-0.5, 0.5)  # [m/s]
    heading: tuple[float, float] = (-math.pi, math.pi)  # [rad]
    ang_vel_z: tuple[float, float] = (-1.0, 1.0)  # [rad/s], range and clip of the yaw rate
    heading_command: bool = True
    heading_stiffness: float = 0.5  # [1/s]
    standing_fraction: float = 0.05  # share of commands that are all zero
    resample_interval_s: float | None = 10.0  # None: a command holds for the whole episode

    def validate(self) -> None:
        for name in ("lin_vel_x", "lin_vel_y", "heading", "ang_vel_z"):
            low, high = getattr(self, name)
            if not low <= high:
                raise TkoopConfigError(f"command range {name}={low, high}: low must be <= high")
        if not 0.0 <= self.standing_fraction <= 1.0:
            raise TkoopConfigError("standing_fraction must lie in [0, 1]")


@dataclass
class TerminationConfig:
    """When a robot counts as fallen (``terminated``)."""

    base_contact: bool = True  # the base body touches anything (IsaacLab base_contact)
    max_tilt_deg: float | None = 60.0  # angle between base z-axis and world z-axis
    min_base_height: float | None = None  # [m]; None: the robot spec's fall_height
    max_joint_speed: float = 1e3  # [rad/s] or [m/s]; above it the simulation counts as unstable


@dataclass
class ResetConfig:
    """Initial state of a fresh episode around the standing state.

    The standing state is the PD equilibrium of the default pose
    (:attr:`tkoop.robots.RobotModel.standing_qpos`); noise is added on top.
    """

    joint_pos_noise: float = 0.0  # uniform +- [rad] around the default pose
    base_height_noise: float = 0.0  # uniform +- [m] on the root height (qpos[2])
    base_yaw_range: float = math.pi  # uniform +- [rad]
    base_lin_vel_noise: float = 0.0  # uniform +- [m/s]
    rough_spawn_clearance: float = 0.03  # [m] lift on rough ground (cells up to 0.025 m)


@dataclass
class RewardConfig:
    """Velocity-tracking reward: ``r = max(0, dt * sum_i w_i * term_i)``.

    Term names are those of :mod:`tkoop.envs.rewards`. Defaults are the design
    prototype's Go2 weights (IsaacLab flat velocity task plus a pose term).
    ``action_rate_l2`` is measured on joint targets [rad], so -0.16 here equals
    IsaacLab's -0.01 on policy actions with action scale 0.25 ((1/0.25)^2 = 16).
    """

    weights: dict[str, float] = field(default_factory=lambda: {
        "track_lin_vel_xy_exp": 1.0,
        "track_ang_vel_z_exp": 0.5,
        "lin_vel_z_l2": -2.0,
        "ang_vel_xy_l2": -0.05,
        "flat_orientation_l2": -2.5,
        "dof_torques_l2": -2e-4,
        "dof_acc_l2": -2.5e-7,
        "action_rate_l2": -0.16,
        "pose_deviation_l2": -0.1,
    })
    tracking_sigma_sq: float = 0.25  # exp(-err^2 / sigma^2)
    clip_nonnegative: bool = True


@dataclass
class LeggedEnvConfig:
    """Everything of :class:`LeggedEnv` that is not the robot, batch or terrain."""

    decimation: int = 4  # physics steps per control step: 5 ms x 4 = 20 ms, 50 Hz
    max_episode_steps: int = 1000
    terrain_seed: int = 0
    commands: CommandConfig = field(default_factory=CommandConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    gait: GaitConfig | None = None  # a gait clock (biped policies; tkoop.envs.gait)
    # the orientation block of the paper's state x_t (tkoop.robots.StateLayout): quat |
    # gravity | none; None: the paper's (quaternion for quadrupeds, none for humanoids)
    state_orientation: str | None = None

    def validate(self) -> None:
        if self.state_orientation is not None:
            from tkoop.robots.spec import ORIENTATIONS

            if self.state_orientation not in ORIENTATIONS:
                raise TkoopConfigError(f"state_orientation must be one of {ORIENTATIONS} or "
                                       f"None, got {self.state_orientation!r}")
        if self.decimation < 1:
            raise TkoopConfigError(f"decimation must be >= 1, got {self.decimation}")
        if self.max_episode_steps < 1:
            raise TkoopConfigError("max_episode_steps must be >= 1")
        self.commands.validate()
        from tkoop.envs.rewards import GAIT_TERMS, REWARD_TERMS

        unknown = set(self.reward.weights) - set(REWARD_TERMS)
        if unknown:
            raise TkoopConfigError(f"unknown reward terms {sorted(unknown)}; known terms are "
                                   f"{sorted(REWARD_TERMS)}")
        clocked = set(self.reward.weights) & set(GAIT_TERMS)
        if clocked and self.gait is None:
            raise TkoopConfigError(f"reward terms {sorted(clocked)} need the gait clock: set "
                                   f"LeggedEnvConfig.gait (env.gait in a recipe config)")
        if self.gait is not None:
            self.gait.validate()
