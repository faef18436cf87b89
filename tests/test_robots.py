"""Robot specs, model loading and terrain, checked against the model files and the paper."""

from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from conftest import ALL_ROBOTS

from tkoop import TkoopConfigError, TkoopModelError
from tkoop.robots import ROBOTS, RoughTerrainConfig, get_robot_spec, load_robot
from tkoop.robots.loading import _drop_missing_visual_meshes

# Section 4.1 / Table 5: n' per robot; Table 4: eps_fail
PAPER_STATE_DIM = {"go2": 35, "a1": 35, "anymal_d": 35, "h1": 45, "g1": 53}
PAPER_EPS_FAIL = {"anymal_d": {"flat": 0.18}, "a1": {"flat": 0.16},
                  "go2": {"flat": 0.16, "rough": 0.12}, "h1": {"flat": 0.15},
                  "g1": {"flat": 0.10, "rough": 0.08}}
PAPER_ACTION_DIM = {"go2": 12, "a1": 12, "anymal_d": 12, "h1": 19, "g1": 23}


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_spec_matches_the_paper(name: str) -> None:
    spec = get_robot_spec(name)
    assert spec.state_layout.dim == PAPER_STATE_DIM[name]
    assert spec.num_joints == PAPER_ACTION_DIM[name]
    assert spec.eps_fail == PAPER_EPS_FAIL[name]
    assert spec.horizon == (24 if name == "h1" else 16)


@pytest.mark.parametrize("name", ALL_ROBOTS + ("h1_isaaclab", "g1_isaaclab"))
def test_position_servos_are_the_papers_pd(name: str) -> None:
    """tau = clip(kp (u - j) - kd dj, +-tau_max), checked on one physics step."""
    robot = load_robot(name)
    model, spec = robot.model, robot.spec
    assert model.nu == spec.num_joints
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], spec.kp)
    np.testing.assert_array_equal(model.actuator_biasprm[:, :3],
                                  np.stack([np.zeros(model.nu), -np.array(spec.kp),
                                            -np.array(spec.kd)], -1))
    np.testing.assert_array_equal(model.actuator_forcerange[:, 1], spec.torque_limit)
    joint_ids = model.actuator_trnid[:, 0]
    np.testing.assert_array_equal(model.actuator_ctrlrange, model.jnt_range[joint_ids])
    data = mujoco.MjData(model)
    data.qpos[:] = robot.standing_qpos
    rng = np.random.default_rng(0)
    data.qvel[robot.dof_adr] = rng.uniform(-2, 2, model.nu)
    data.ctrl[:] = robot.u_min + rng.uniform(0, 1, model.nu) * (robot.u_max - robot.u_min)
    mujoco.mj_forward(model, data)
    j, dj = data.qpos[robot.qpos_adr], data.qvel[robot.dof_adr]
    tau = np.clip(np.array(spec.kp) * (data.ctrl - j) - np.array(spec.kd) * dj,
                  -np.array(spec.torque_limit), spec.torque_limit)
    np.testing.assert_allclose(data.actuator_force, tau, rtol=1e-12, atol=1e-9)
    assert model.opt.timestep == 0.005


def test_unknown_robot_names_the_choices() -> None:
    with pytest.raises(TkoopConfigError, match="registered robots are .*go2"):
        get_robot_spec("spot")


def test_g1_has_the_23_dof_of_the_paper() -> None:
    robot = load_robot("g1")
    names = {mujoco.mj_id2name(robot.model, mujoco.mjtObj.mjOBJ_JOINT, i)
             for i in range(robot.model.njnt)}
    for removed in robot.spec.removed_joints:
        assert removed not in names
    assert robot.model.nu == 23 and robot.model.nv == 6 + 23


def _inertial_masses(xml_file: pathlib.Path) -> dict[str, float]:
    """body name -> <inertial mass> read from an MJCF file with ElementTree."""
    tree = ET.parse(xml_file)
    return {b.get("name"): float(b.find("inertial").get("mass"))
            for b in tree.iter("body") if b.find("inertial") is not None}


@pytest.mark.parametrize("name,entry", [("go2", "unitree_go2/go2.xml"),
                                        ("a1", "unitree_a1/a1.xml")])
def test_missing_visual_meshes_leave_physics_unchanged(name: str, entry: str) -> None:
    """Go2 lacks base_4.obj and A1 calf.obj/trunk.obj: their geoms go, masses stay."""
    xml_file = pathlib.Path(os.environ["MENAGERIE_ROOT"]) / entry
    robot = load_robot(name)
    model = robot.model
    for body, mass in _inertial_masses(xml_file).items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        assert model.body_mass[bid] == pytest.approx(mass, abs=1e-12)
    spec = mujoco.MjSpec.from_file(str(xml_file))
    colliding = sum(1 for g in spec.geoms if g.contype != 0 or g.conaffinity != 0)
    model_colliding = sum(1 for g in range(model.ngeom)
                          if model.geom_contype[g] or model.geom_conaffinity[g])
    assert model_colliding == colliding + 1  # + the floor


def test_missing_collision_mesh_is_an_error(tmp_path: pathlib.Path) -> None:
    xml = tmp_path / "robot.xml"
    xml.write_text("""<mujoco><asset><mesh name="m" file="gone.stl"/></asset><worldbody>
      <body><freejoint/><geom type="mesh" mesh="m" contype="1" conaffinity="1"/></body>
      </worldbody></mujoco>""")
    spec = mujoco.MjSpec.from_file(str(xml))
    with pytest.raises(TkoopModelError, match="collision mesh 'm'.*restore the file"):
        _drop_missing_visual_meshes(spec, xml)


def test_anymal_mass_equals_the_urdf_sum(anymal_urdf: pathlib.Path) -> None:
    """ElementTree skips commented-out links (the hatch): their sum is the robot's mass."""
    urdf_sum = sum(float(m.get("value")) for m in ET.parse(anymal_urdf).iter("mass"))
    robot = load_robot("anymal_d")
    assert mujoco.mj_getTotalmass(robot.model) == pytest.approx(urdf_sum, abs=1e-9)
    assert urdf_sum == pytest.approx(51.6, abs=0.1)
    assert robot.model.nu == 12 and robot.model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_anymal_loads_from_a_url(anymal_urdf: pathlib.Path) -> None:
    robot = load_robot("anymal_d", model_path=anymal_urdf.resolve().as_uri())
    assert robot.model.nu == 12


def test_missing_model_files_say_what_to_do(monkeypatch: pytest.MonkeyPatch,
                                            tmp_path: pathlib.Path) -> None:
    monkeypatch.delenv("TKOOP_ANYMAL_D_URDF")
    with pytest.raises(TkoopModelError, match="TKOOP_ANYMAL_D_URDF"):
        load_robot("anymal_d")
    with pytest.raises(TkoopModelError, match="does not exist"):
        load_robot("go2", model_path=str(tmp_path / "nope.xml"))
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(TkoopModelError, match="MENAGERIE_ROOT"):
        load_robot("go2")


def test_rough_terrain_follows_section_4_1() -> None:
    cfg = RoughTerrainConfig()
    heights = cfg.heights(seed=3)
    levels = np.round(heights / 0.005).astype(int)
    np.testing.assert_allclose(heights, levels * 0.005, atol=1e-12)  # 0.005 m steps
    assert set(np.unique(levels)) == {1, 2, 3, 4, 5}  # 0.005 ... 0.025 m, all used
    np.testing.assert_array_equal(heights, cfg.heights(seed=3))
    assert not np.array_equal(heights, cfg.heights(seed=4))
    robot = load_robot("go2", "rough", terrain_seed=3)
    model = robot.model
    stored = model.hfield_data.reshape(model.hfield_nrow[0], model.hfield_ncol[0])
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    surface = model.geom_pos[floor, 2] + stored * model.hfield_size[0, 2]
    np.testing.assert_allclose(surface, heights, atol=1e-6)
    # a ray cast straight down onto a cell centre hits that cell's height
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    row, col = 37, 121
    x = -cfg.half_extent + col * cfg.cell_size
    y = -cfg.half_extent + row * cfg.cell_size
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0, 0, -1.0]),
                         None, 1, -1, geomid)
    assert 1.0 - dist == pytest.approx(heights[row, col], abs=1e-6)
    # a robot spawned at the edge of the spawn square and walking 20 s at 1 m/s (a PPO
    # episode) stays on the field: the ray still hits the heightfield there
    reach = robot.spawn_half_extent + 20.0
    assert reach < cfg.half_extent - cfg.cell_size
    dist = mujoco.mj_ray(model, data, np.array([reach, reach, 1.0]), np.array([0, 0, -1.0]),
                         None, 1, -1, geomid)
    assert dist > 0 and geomid[0] == floor
    with pytest.raises(TkoopConfigError, match="spawn_half_extent"):
        RoughTerrainConfig(half_extent=5.0, spawn_half_extent=5.0)


def test_unknown_terrain() -> None:
    with pytest.raises(TkoopConfigError, match="unknown terrain 'ice'"):
        load_robot("go2", "ice")


def test_registry_is_complete() -> None:
    assert set(ROBOTS) >= set(ALL_ROBOTS)


def test_isaaclab_gain_variants_carry_isaaclabs_values() -> None:
    """H1_CFG / G1_CFG of isaaclab_assets, joint by joint; everything else is the base spec's."""
    h1, h1_rl = get_robot_spec("h1"), get_robot_spec("h1_isaaclab")
    leg = {"hip_yaw": (150, 5), "hip_roll": (150, 5), "hip_pitch": (200, 5), "knee": (200, 5),
           "ankle": (20, 4)}
    expected = [leg[j.split("_", 1)[1]] for j in h1.joints[:10]] + [(200, 5)] + [(40, 10)] * 8
    assert list(zip(h1_rl.kp, h1_rl.kd)) == expected
    g1, g1_rl = get_robot_spec("g1"), get_robot_spec("g1_isaaclab")
    leg = [(200, 5), (150, 5), (150, 5), (200, 5), (20, 2), (20, 2)]  # pitch, roll, yaw, knee,
    assert list(zip(g1_rl.kp, g1_rl.kd)) == leg * 2 + [(200, 5)] + [(40, 10)] * 10  # ankles
    for base, variant in ((h1, h1_rl), (g1, g1_rl)):
        assert (variant.joints, variant.default_pose, variant.torque_limit, variant.eps_fail,
                variant.horizon) == (base.joints, base.default_pose, base.torque_limit,
                                     base.eps_fail, base.horizon)


def test_with_gains_needs_exactly_one_pattern_per_joint() -> None:
    go2 = get_robot_spec("go2")
    with pytest.raises(TkoopConfigError, match="matches 0 gain patterns"):
        go2.with_gains("go2_soft", {r".*_hip_joint": (10.0, 0.5)}, source="test")
    with pytest.raises(TkoopConfigError, match="matches 2 gain patterns"):
        go2.with_gains("go2_soft", {r".*": (10.0, 0.5), r"FL_.*": (5.0, 0.1)}, source="test")
    soft = go2.with_gains("go2_soft", {r".*": (10.0, 0.25)}, source="test")
    assert soft.kp == (10.0,) * 12 and soft.kd == (0.25,) * 12 and soft.name == "go2_soft"
