"""Robot specifications and the paper's state layout.

A :class:`RobotSpec` is pure data: where the model comes from, which joints are
actuated and in which order, the standing pose, the PD gains of the low-level
controller and the paper's failure threshold. :mod:`tkoop.robots.loading` turns
a spec into a compiled ``mujoco.MjModel``.

The low-level controller is the paper's PD (Section 4.1), run by MuJoCo's
position actuators at the physics rate (200 Hz):

.. math::

    \\tau = k_p \\circ (j^d - j) - k_d \\circ \\dot j, \\qquad
    |\\tau| \\le \\tau_{max}

with the joint target :math:`j^d = u_t` the action.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from tkoop.errors import TkoopConfigError
from tkoop.options import STATE_ORIENTATIONS

RobotKind = Literal["quadruped", "humanoid"]
Terrain = Literal["flat", "rough"]


Orientation = Literal["quat", "gravity", "none"]
ORIENTATIONS = STATE_ORIENTATIONS


@dataclass(frozen=True)
class StateLayout:
    """The paper's system state :math:`x_t` (Section 4.1).

    Quadrupeds: :math:`x = (j, \\dot j, p^z, \\dot p, r, \\dot r)`, humanoids drop the
    orientation :math:`r` (the paper calls it optional for them):
    :math:`x = (j, \\dot j, p^z, \\dot p, \\dot r)`.

    - ``joint_pos`` j (J,) [rad], local joint coordinates
    - ``joint_vel`` dj (J,) [rad/s]
    - ``base_height`` p^z (1,) [m], world z of the root frame
    - ``base_lin_vel`` dp (3,) [m/s], root linear velocity in the world frame
    - ``base_quat`` r (4,) quaternion (w, x, y, z), world frame (``orientation="quat"``)
    - ``base_gravity`` g_b (3,) the unit gravity vector in the base frame,
      :math:`g_b = R^\\top (0, 0, -1)` (``orientation="gravity"``): the tilt alone, blind to
      the heading, smooth and without the quaternion's sign ambiguity; upright is (0, 0, -1)
    - ``base_ang_vel`` dr (3,) [rad/s], root angular velocity in the world frame

    So 2 J + 11 dims for quadrupeds (35 for J = 12) and 2 J + 7 for humanoids
    (45 for H1, J = 19; 53 for G1-23, J = 23), 2 J + 10 with gravity.

    >>> StateLayout(19, orientation="gravity").dim
    48
    """

    num_joints: int
    orientation: Orientation = "quat"

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATIONS:
            raise TkoopConfigError(f"state orientation must be one of {ORIENTATIONS}, got "
                                   f"{self.orientation!r}")

    @property
    def with_orientation(self) -> bool:
        """True when the state holds the root quaternion (the quadrupeds' paper layout)."""
        return self.orientation == "quat"

    @property
    def fields(self) -> tuple[tuple[str, int], ...]:
        """(name, size) of each block, in order."""
        blocks = [
            ("joint_pos", self.num_joints),
            ("joint_vel", self.num_joints),
            ("base_height", 1),
            ("base_lin_vel", 3),
        ]
        if self.orientation == "quat":
            blocks.append(("base_quat", 4))
        elif self.orientation == "gravity":
            blocks.append(("base_gravity", 3))
        blocks.append(("base_ang_vel", 3))
        return tuple(blocks)

    @property
    def dim(self) -> int:
        """n', the state dimension."""
        return sum(size for _, size in self.fields)

    def slices(self) -> dict[str, slice]:
        """name -> slice into the state vector."""
        out, start = {}, 0
        for name, size in self.fields:
            out[name] = slice(start, start + size)
            start += size
        return out

    def weights(self, blocks: Mapping[str, float], joints: Mapping[int, float] | None = None
                ) -> list[float]:
        """A per-dimension weight vector (n',): 1 everywhere, ``blocks[name]`` on each entry
        of block ``name``, then ``joints[i]`` on joint i's position and velocity entries.

        >>> StateLayout(2, "none").weights({"base_height": 10.0}, joints={1: 0.0})
        [1.0, 0.0, 1.0, 0.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
        """
        sl = self.slices()
        unknown = sorted(set(blocks) - set(sl))
        if unknown:
            raise TkoopConfigError(f"state weights name blocks {unknown} that this state "
                                   f"does not have; its blocks are {list(sl)}")
        out = [1.0] * self.dim
        for name, weight in blocks.items():
            if weight < 0:
                raise TkoopConfigError(f"state weight {name}={weight}: weights must be >= 0")
            for i in range(sl[name].start, sl[name].stop):
                out[i] = float(weight)
        for joint, weight in (joints or {}).items():
            if not 0 <= joint < self.num_joints or weight < 0:
                raise TkoopConfigError(f"joint weight {joint}={weight}: need 0 <= joint < "
                                       f"{self.num_joints} and weight >= 0")
            out[joint] = out[self.num_joints + joint] = float(weight)
        return out

    def to_dict(self) -> dict:
        """A JSON-serialisable description (stored with datasets). The paper's layouts keep
        the form datasets were stored with before the gravity option existed."""
        out = {"num_joints": self.num_joints, "with_orientation": self.with_orientation,
               "fields": [list(f) for f in self.fields], "dim": self.dim}
        if self.orientation == "gravity":
            out["orientation"] = "gravity"
        return out

    @classmethod
    def from_dict(cls, payload: Mapping) -> StateLayout:
        orientation = payload.get("orientation") or (
            "quat" if payload["with_orientation"] else "none")
        return cls(int(payload["num_joints"]), orientation)


@dataclass(frozen=True)
class MenagerieSource:
    """A model of MuJoCo Menagerie, resolved by the ``mujoco-menagerie`` package."""

    robot: str  # menagerie name, e.g. "unitree_go2"
    entry: str  # model file inside the robot folder, e.g. "go2.xml"


@dataclass(frozen=True)
class FileSource:
    """A MuJoCo model file (MJCF) on disk: a user's own robot."""

    path: str


@dataclass(frozen=True)
class UrdfSource:
    """A URDF file: a path, a ``file://``/``https://`` URL, or found via an env variable."""

    env_var: str  # variable holding a folder with the URDF, or the URDF file/URL itself
    filename: str  # file name inside that folder
    default_hint: str  # where users get it (printed in the error when it is missing)


@dataclass(frozen=True)
class RobotSpec:
    """Everything tkoop needs to know about one robot of the paper."""

    name: str
    display_name: str
    kind: RobotKind
    source: MenagerieSource | UrdfSource | FileSource
    base_body: str  # the floating root body
    joints: tuple[str, ...]  # actuated joints, fixed order = action order = state order
    default_pose: tuple[float, ...]  # standing joint targets q0 [rad]
    kp: tuple[float, ...]  # [N m / rad]
    kd: tuple[float, ...]  # [N m s / rad]
    torque_limit: tuple[float, ...]  # [N m]
    eps_fail: dict[str, float]  # terrain -> Table 4 threshold on E_JrPE [rad]
    fall_height: float  # terminate when the root is lower than this [m]
    gains_source: str  # citation of gains and pose
    removed_joints: tuple[str, ...] = ()  # joints welded away (G1 29 -> 23 DoF)
    feet: tuple[str, ...] = ()  # foot bodies, left first (contact and height sensors; the gait
    # clock of tkoop.envs.gait needs them)
    notes: str = ""
    horizon: int = 16  # H of the paper (Table 5): 24 for H1, 16 otherwise
    # MjOption fields set on top of the model file's, e.g. {"impratio": 100.0}
    physics_options: dict[str, float | int] = field(default_factory=dict)
    # True: the PD alone holds the default pose, and episodes start from that equilibrium;
    # False (RL gains of a humanoid): they start from the kinematic default pose with the feet
    # on the ground (IsaacLab's init_state), and a walking policy must balance the robot
    stands_on_pd: bool = True

    def __post_init__(self) -> None:
        n = len(self.joints)
        for label, values in (("default_pose", self.default_pose), ("kp", self.kp),
                              ("kd", self.kd), ("torque_limit", self.torque_limit)):
            if len(values) != n:
                raise TkoopConfigError(
                    f"robot {self.name!r}: {label} has {len(values)} entries but the spec "
                    f"lists {n} joints; give one value per joint, in joint order")

    def with_gains(self, name: str, gains: Mapping[str, tuple[float, float]], source: str,
                   display_name: str | None = None, stands_on_pd: bool = True) -> RobotSpec:
        """This robot under other PD gains, as a spec of its own (register it with
        :func:`tkoop.robots.register_robot` to use it by ``name``).

        ``gains`` maps a regular expression over joint names (``re.fullmatch``) to
        (k_p [N m/rad], k_d [N m s/rad]); every joint must match exactly one pattern. The
        model, pose, torque limits and eps_fail stay; ``source`` replaces ``gains_source``;
        ``stands_on_pd=False`` for gains that cannot hold the default pose open loop.
        """
        kp, kd = [], []
        for joint in self.joints:
            hits = [pattern for pattern in gains if re.fullmatch(pattern, joint)]
            if len(hits) != 1:
                raise TkoopConfigError(
                    f"robot {name!r}: joint {joint!r} of {self.name!r} matches "
                    f"{len(hits)} gain patterns ({hits}); give exactly one per joint")
            kp.append(float(gains[hits[0]][0]))
            kd.append(float(gains[hits[0]][1]))
        return dataclasses.replace(self, name=name, kp=tuple(kp), kd=tuple(kd),
                                   gains_source=source, stands_on_pd=stands_on_pd,
                                   display_name=display_name or f"{self.display_name} ({name})")

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def state_layout(self) -> StateLayout:
        """The paper's state: with the root quaternion for quadrupeds, without orientation
        for humanoids."""
        return self.layout()

    def layout(self, orientation: str | None = None) -> StateLayout:
        """The state with ``orientation`` (``quat``, ``gravity``, ``none``; None: the
        paper's choice for this kind of robot, :attr:`state_layout`)."""
        if orientation is None:
            orientation = "quat" if self.kind == "quadruped" else "none"
        return StateLayout(self.num_joints, orientation)

    def failure_threshold(self, terrain: str) -> float:
        """eps_fail of Table 4 for this robot on ``terrain``."""
        if terrain not in self.eps_fail:
            raise TkoopConfigError(
                f"the paper gives no eps_fail for {self.name!r} on {terrain!r} terrain "
                f"(it has {sorted(self.eps_fail)}); pass eps_fail explicitly")
        return self.eps_fail[terrain]
