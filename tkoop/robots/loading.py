"""Turns a :class:`RobotSpec` into a compiled MuJoCo model.

Steps, all through ``mujoco.MjSpec`` (the model files are never edited):

1. Load the robot file: Menagerie models through the ``mujoco-menagerie``
   package (``MENAGERIE_ROOT`` points it at a local copy, otherwise it downloads
   on first use); ANYmal D from its URDF with visuals discarded, static bodies
   kept (``fusestatic="false"``) and inertias from the file
   (``inertiafromgeom="false"``), then a free joint on the base.
2. Drop visual geoms whose mesh file is missing (their geoms have
   contype = conaffinity = 0, so physics does not change); a missing mesh of a
   colliding geom is an error.
3. Weld away ``spec.removed_joints`` (G1 29 -> 23 DoF) and remove every
   actuator, sensor and keyframe of the file.
4. Add one position servo per joint: ``gainprm = kp``, ``biasprm = (0, -kp, -kd)``,
   force range +-torque limit, control range = the joint range (so the action
   bounds [u_min, u_max] are the joint limits), plus one ``actuatorfrc`` sensor
   per actuator and a contact sensor on the base body.
5. Physics at 5 ms steps (200 Hz, the paper's low-level rate), implicitfast.
"""

from __future__ import annotations

import os
import pathlib
import re
import urllib.request
from dataclasses import dataclass, field

import mujoco
import numpy as np

from tkoop.errors import TkoopModelError
from tkoop.robots.spec import FileSource, MenagerieSource, RobotSpec, UrdfSource
from tkoop.robots.terrain import RoughTerrainConfig, add_ground

PHYSICS_DT = 0.005  # [s], 200 Hz
URDF_COMPILER = ('<mujoco><compiler discardvisual="true" fusestatic="false" '
                 'inertiafromgeom="false"/></mujoco>')


@dataclass
class RobotModel:
    """A compiled robot with the indices the env needs."""

    spec: RobotSpec
    terrain: str
    model: mujoco.MjModel
    qpos_adr: np.ndarray  # (J,) qpos index of each actuated joint
    dof_adr: np.ndarray  # (J,) qvel index of each actuated joint
    u_min: np.ndarray  # (J,) lowest joint target [rad] (joint range)
    u_max: np.ndarray  # (J,)
    base_body_id: int
    actuator_force_adr: np.ndarray  # (J,) sensordata index of each actuator force
    base_contact_adr: int  # sensordata index of the base contact count
    spawn_half_extent: float  # robots spawn in [-e, e]^2 (0 on flat ground) [m]
    standing_qpos: np.ndarray  # (nq,) PD equilibrium holding the default pose, at the origin
    foot_contact_adr: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    foot_height_adr: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    # (F,) sensordata index of each foot's contact flag and of its world z [m]

    @property
    def num_joints(self) -> int:
        return len(self.qpos_adr)


def _menagerie_file(source: MenagerieSource) -> pathlib.Path:
    try:
        import mujoco_menagerie
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise TkoopModelError("the mujoco-menagerie package is missing: pip install "
                              "mujoco-menagerie") from exc
    try:
        folder = pathlib.Path(mujoco_menagerie.get(source.robot).path())
    except Exception as exc:
        root = os.environ.get("MENAGERIE_ROOT")
        where = (f"MENAGERIE_ROOT={root} does not hold {source.robot}/" if root else
                 "the download failed (no network?)")
        raise TkoopModelError(
            f"cannot get Menagerie model {source.robot!r}: {where}. Set MENAGERIE_ROOT to a "
            f"MuJoCo Menagerie checkout, or connect to the internet so that mujoco-menagerie "
            f"can download it ({exc})") from exc
    path = folder / source.entry
    if not path.is_file():
        raise TkoopModelError(f"model file {path} is missing; re-download {source.robot} "
                              f"(mujoco_menagerie.prefetch) or fix MENAGERIE_ROOT")
    return path


def _urdf_text(source: UrdfSource, model_path: str | None) -> tuple[str, str]:
    """Returns (URDF text, where it came from)."""
    where = model_path or os.environ.get(source.env_var)
    if not where:
        raise TkoopModelError(f"no URDF for this robot: {source.default_hint}")
    if re.match(r"^[a-z]+://", where):
        url = where if where.endswith(".urdf") else where.rstrip("/") + "/" + source.filename
        try:
            with urllib.request.urlopen(url, timeout=30) as response:
                return response.read().decode(), url
        except OSError as exc:
            raise TkoopModelError(f"cannot download URDF {url}: {exc}; "
                                  f"{source.default_hint}") from exc
    path = pathlib.Path(where)
    if path.is_dir():
        path = path / source.filename
    if not path.is_file():
        raise TkoopModelError(f"URDF file {path} does not exist; {source.default_hint}")
    return path.read_text(), str(path)


def _load_urdf(text: str, base_body: str) -> mujoco.MjSpec:
    text = re.sub(r"(<robot[^>]*>)", r"\1" + URDF_COMPILER, text, count=1)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except ValueError as exc:
        raise TkoopModelError(f"MuJoCo cannot parse the URDF: {exc}") from exc
    base = spec.body(base_body)
    if base is None:
        raise TkoopModelError(f"the URDF has no link {base_body!r} to use as floating base")
    base.add_freejoint(name="root")
    return spec


def _drop_missing_visual_meshes(spec: mujoco.MjSpec, model_file: pathlib.Path) -> list[str]:
    meshdir = model_file.parent / (spec.meshdir or "")
    missing = {m.name for m in spec.meshes if m.file and not (meshdir / m.file).is_file()}
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname in missing:
            if geom.contype != 0 or geom.conaffinity != 0:
                raise TkoopModelError(
                    f"collision mesh {geom.meshname!r} of {model_file.name} is missing under "
                    f"{meshdir}: physics would change; restore the file")
            spec.delete(geom)
    for mesh in list(spec.meshes):
        if mesh.name in missing:
            spec.delete(mesh)
    return sorted(missing)


def build_spec(robot: RobotSpec, terrain: str = "flat", *, terrain_seed: int = 0,
               model_path: str | None = None,
               rough: RoughTerrainConfig | None = None) -> tuple[mujoco.MjSpec, float]:
    """The editable ``MjSpec`` of ``robot`` on ``terrain`` and the spawn half extent."""
    if isinstance(robot.source, (MenagerieSource, FileSource)):
        if model_path:
            model_file = pathlib.Path(model_path)
        elif isinstance(robot.source, FileSource):
            model_file = pathlib.Path(robot.source.path).expanduser()
        else:
            model_file = _menagerie_file(robot.source)
        if not model_file.is_file():
            raise TkoopModelError(f"model file {model_file} does not exist")
        spec = mujoco.MjSpec.from_file(str(model_file))
        _drop_missing_visual_meshes(spec, model_file)
    else:
        text, _ = _urdf_text(robot.source, model_path)
        spec = _load_urdf(text, robot.base_body)
    for name in robot.removed_joints:
        joint = spec.joint(name)
        if joint is None:
            raise TkoopModelError(f"{robot.name}: joint {name!r} to remove is not in the model")
        spec.delete(joint)
    for element in list(spec.actuators) + list(spec.sensors) + list(spec.keys):
        spec.delete(element)
    for name, kp, kd, tau in zip(robot.joints, robot.kp, robot.kd, robot.torque_limit):
        joint = spec.joint(name)
        if joint is None:
            raise TkoopModelError(f"{robot.name}: joint {name!r} of the spec is not in the model")
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kd)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-tau, tau]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = list(joint.range) if joint.limited != mujoco.mjtLimited.mjLIMITED_FALSE \
            else [-np.pi, np.pi]
        spec.add_sensor(name=f"force_{name}", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                        objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=name)
    # data="found" (1), reduce="mindist" (1), num=1: 1 when the base body touches anything
    spec.add_sensor(name="base_contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_BODY, objname=robot.base_body, intprm=[1, 1, 1])
    for foot in robot.feet:  # the gait clock's inputs: touching anything, and the position
        spec.add_sensor(name=f"contact_{foot}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=foot, intprm=[1, 1, 1])
        spec.add_sensor(name=f"pos_{foot}", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=foot)
    spec.option.timestep = PHYSICS_DT
    for key, value in robot.physics_options.items():
        setattr(spec.option, key, value)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    half_extent = add_ground(spec, terrain, seed=terrain_seed, rough=rough)
    return spec, half_extent


def _standing_height(model: mujoco.MjModel, robot: RobotSpec, qpos_adr: np.ndarray) -> float:
    """Root z at which the lowest colliding point of the default pose touches z = 0."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[0:7] = (0, 0, 0, 1, 0, 0, 0)
    data.qpos[qpos_adr] = robot.default_pose
    mujoco.mj_kinematics(model, data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    lowest = np.inf
    for g in range(model.ngeom):
        if g == floor or (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0):
            continue
        z, rot, size = data.geom_xpos[g, 2], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            bottom = z - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            bottom = z - abs(rot[2, 2]) * size[1] - size[0]
        else:  # box, cylinder, mesh: the rotated axis-aligned bounding box
            half = model.geom_aabb[g, 3:]
            bottom = z + rot[2] @ model.geom_aabb[g, :3] - np.abs(rot[2]) @ half
        lowest = min(lowest, bottom)
    return float(-lowest)


def _settled_standing_qpos(model: mujoco.MjModel, robot: RobotSpec, qpos_adr: np.ndarray,
                           seconds: float = 2.0, max_tilt_deg: float = 10.0) -> np.ndarray:
    """The standing state: PD equilibrium of the default pose as target.

    Position servos with finite gains sag under the robot's weight (Go2 at
    kp 25 settles about 0.09 m below the kinematic standing height), so the
    robot is dropped from the kinematic height onto flat ground holding q0 for
    ``seconds``; the settled configuration, with x, y and yaw zeroed, is where
    every episode starts. A robot that tips over doing so cannot stand with
    its spec's gains and pose: that is an error, not a silent fall. A spec with
    ``stands_on_pd=False`` (RL gains) starts from the kinematic pose instead, 5 mm above
    the ground, as IsaacLab's ``init_state``.
    """
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[0:7] = (0.0, 0.0, _standing_height(model, robot, qpos_adr) + 0.005, 1, 0, 0, 0)
    data.qpos[qpos_adr] = robot.default_pose
    if not robot.stands_on_pd:
        return data.qpos.copy()
    data.ctrl[:] = robot.default_pose
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
    quat = data.qpos[3:7].copy()
    up_z = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)  # world z of the body z-axis
    if not np.isfinite(data.qpos).all() or up_z < np.cos(np.radians(max_tilt_deg)):
        raise TkoopModelError(
            f"{robot.name} does not stand holding its default pose (tilt "
            f"{np.degrees(np.arccos(np.clip(up_z, -1, 1))):.0f} deg after {seconds} s): raise the "
            f"PD gains kp/kd or change default_pose in its RobotSpec")
    yaw = np.arctan2(2 * (quat[0] * quat[3] + quat[1] * quat[2]),
                     1 - 2 * (quat[2] ** 2 + quat[3] ** 2))
    unyaw = np.array([np.cos(-yaw / 2), 0.0, 0.0, np.sin(-yaw / 2)])
    level = np.empty(4)
    mujoco.mju_mulQuat(level, unyaw, quat)
    qpos = data.qpos.copy()
    qpos[0:2] = 0.0
    qpos[3:7] = level
    return qpos


def load_robot(robot: RobotSpec | str, terrain: str = "flat", *, terrain_seed: int = 0,
               model_path: str | None = None,
               rough: RoughTerrainConfig | None = None) -> RobotModel:
    """Compiles ``robot`` on ``terrain`` and gathers the indices the env uses."""
    if isinstance(robot, str):
        from tkoop.robots import get_robot_spec

        robot = get_robot_spec(robot)
    spec, half_extent = build_spec(robot, terrain, terrain_seed=terrain_seed,
                                   model_path=model_path, rough=rough)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise TkoopModelError(f"MuJoCo cannot compile {robot.name}: {exc}") from exc
    if model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise TkoopModelError(f"{robot.name}: the first joint must be the free root joint")
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joints]
    aids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in robot.joints]
    if aids != list(range(model.nu)):
        raise TkoopModelError(f"{robot.name}: actuator order differs from the spec's joint order")
    qpos_adr = model.jnt_qposadr[jids].astype(np.int64)
    sensor_adr = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i): model.sensor_adr[i]
                  for i in range(model.nsensor)}
    return RobotModel(
        spec=robot,
        terrain=terrain,
        model=model,
        qpos_adr=qpos_adr,
        dof_adr=model.jnt_dofadr[jids].astype(np.int64),
        u_min=model.actuator_ctrlrange[:, 0].copy(),
        u_max=model.actuator_ctrlrange[:, 1].copy(),
        base_body_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.base_body),
        actuator_force_adr=np.array([sensor_adr[f"force_{n}"] for n in robot.joints]),
        base_contact_adr=int(sensor_adr["base_contact"]),
        foot_contact_adr=np.array([sensor_adr[f"contact_{f}"] for f in robot.feet], np.int64),
        foot_height_adr=np.array([sensor_adr[f"pos_{f}"] + 2 for f in robot.feet], np.int64),
        spawn_half_extent=half_extent,
        # settled on flat ground whatever the terrain: the same standing posture on every
        # ground (on rough ground it spawns with a clearance above the highest cell)
        standing_qpos=_settled_standing_qpos(
            model if terrain == "flat" else
            build_spec(robot, "flat", model_path=model_path)[0].compile(), robot, qpos_adr),
    )
