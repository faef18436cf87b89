"""The five robots of the paper (Table 3) as :class:`RobotSpec` entries.

Gains, poses and torque limits are taken from the sources in
``docs/references.md`` ("Locomotion settings") and cited per robot in ``gains_source``.
eps_fail is Table 4 of the paper. Joint order is the model's qpos order (which
is also its actuator order); note that A1 lists FR, FL, RR, RL while Go2 lists
FL, FR, RL, RR, exactly as Menagerie does.
"""

from __future__ import annotations

import mujoco

from tkoop.robots.spec import MenagerieSource, RobotSpec, UrdfSource


def _legs(prefixes: tuple[str, ...], parts: tuple[str, ...], suffix: str = "") -> tuple[str, ...]:
    return tuple(f"{p}_{q}{suffix}" for p in prefixes for q in parts)


_GO2_JOINTS = _legs(("FL", "FR", "RL", "RR"), ("hip", "thigh", "calf"), "_joint")
GO2 = RobotSpec(
    name="go2",
    display_name="Unitree Go2",
    kind="quadruped",
    source=MenagerieSource("unitree_go2", "go2.xml"),
    base_body="base",
    joints=_GO2_JOINTS,
    default_pose=(0.0, 0.9, -1.8) * 4,
    kp=(25.0,) * 12,
    kd=(0.5,) * 12,
    torque_limit=(23.5,) * 12,
    eps_fail={"flat": 0.16, "rough": 0.12},
    fall_height=0.15,
    gains_source=(
        "kp 25, kd 0.5, effort 23.5: IsaacLab UNITREE_GO2_CFG (DCMotor, isaaclab_assets/robots/"
        "unitree.py); pose (0, 0.9, -1.8) per leg: Menagerie key 'home' (used by the design "
        "prototype PPO that learned flat walking on this machine)"),
)

A1 = RobotSpec(
    name="a1",
    display_name="Unitree A1",
    kind="quadruped",
    source=MenagerieSource("unitree_a1", "a1.xml"),
    base_body="trunk",
    joints=_legs(("FR", "FL", "RR", "RL"), ("hip", "thigh", "calf"), "_joint"),
    default_pose=(0.0, 0.9, -1.8) * 4,
    kp=(25.0,) * 12,
    kd=(0.5,) * 12,
    torque_limit=(33.5,) * 12,
    eps_fail={"flat": 0.16},
    fall_height=0.15,
    gains_source=(
        "kp 25, kd 0.5, effort 33.5: IsaacLab UNITREE_A1_CFG (DCMotor); pose: Menagerie key "
        "'home'"),
)

_ANYMAL_LEGS = ("LF", "RF", "LH", "RH")
ANYMAL_D = RobotSpec(
    name="anymal_d",
    display_name="ANYbotics ANYmal D",
    kind="quadruped",
    source=UrdfSource(
        env_var="TKOOP_ANYMAL_D_URDF",
        filename="anymal.urdf",
        default_hint=(
            "ANYbotics' anymal_d_simple_description (github.com/ANYbotics/anymal_d_simple_"
            "description, urdf/anymal.urdf): set TKOOP_ANYMAL_D_URDF to that folder, file or "
            "URL, or pass model_path=")),
    base_body="base",
    joints=_legs(_ANYMAL_LEGS, ("HAA", "HFE", "KFE")),
    # HAA 0, front HFE +0.4 / hind -0.4, front KFE -0.8 / hind +0.8 (IsaacLab ANYMAL_D_CFG)
    default_pose=(0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8),
    kp=(80.0,) * 12,
    kd=(2.0,) * 12,
    torque_limit=(80.0,) * 12,
    eps_fail={"flat": 0.18},
    fall_height=0.25,
    physics_options={"cone": int(mujoco.mjtCone.mjCONE_ELLIPTIC), "impratio": 100.0},
    gains_source=(
        "kp 80, kd 2: legged_gym anymal_c config (the paper's IsaacLab default is an LSTM "
        "actuator net, which MuJoCo cannot run; IsaacLab's DC fallback kp 40 lets the robot sink "
        "onto its hips here); effort 80: URDF <limit effort>; pose: IsaacLab ANYMAL_D_CFG "
        "init_state; elliptic cone, impratio 100: Menagerie anymal_c.xml (without them the feet "
        "creep outward under load)"),
    notes="Built from the URDF: free joint, 12 position actuators, floor and home pose added.",
)

_H1_JOINTS = (
    "left_hip_yaw", "left_hip_roll", "left_hip_pitch", "left_knee", "left_ankle",
    "right_hip_yaw", "right_hip_roll", "right_hip_pitch", "right_knee", "right_ankle",
    "torso",
    "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
    "right_shoulder_pitch", "right_shoulder_roll", "right_shoulder_yaw", "right_elbow",
)
# Playground H1 (h1 XML of mujoco_playground): position kp 800 on the legs, 400 on torso and
# arms, dampratio 1; the kd below are MuJoCo's dampratio-1 values for this model at qpos0.
_H1_LEG_KP, _H1_LEG_KD = (800.0,) * 5, (21.0, 45.5, 35.9, 21.4, 18.3)
_H1_ARM_KP, _H1_ARM_KD = (400.0,) * 4, (19.5, 19.7, 13.8, 13.9)
H1 = RobotSpec(
    name="h1",
    display_name="Unitree H1",
    kind="humanoid",
    source=MenagerieSource("unitree_h1", "h1.xml"),
    base_body="pelvis",
    joints=_H1_JOINTS,
    # IsaacLab H1_CFG init_state: hip_pitch -0.28, knee 0.79, ankle -0.52,
    # shoulder_pitch 0.28, elbow 0.52
    default_pose=(0.0, 0.0, -0.28, 0.79, -0.52) * 2 + (0.0,) + (0.28, 0.0, 0.0, 0.52) * 2,
    kp=_H1_LEG_KP * 2 + (400.0,) + _H1_ARM_KP * 2,
    kd=_H1_LEG_KD * 2 + (20.6,) + _H1_ARM_KD * 2,
    # Menagerie h1.xml motor ctrlrange: hip 200, knee 300, ankle 40, torso 200,
    # shoulder pitch/roll 40, shoulder yaw / elbow 18
    torque_limit=(200.0, 200.0, 200.0, 300.0, 40.0) * 2 + (200.0,) + (40.0, 40.0, 18.0, 18.0) * 2,
    eps_fail={"flat": 0.15},
    fall_height=0.6,
    horizon=24,
    feet=("left_ankle_link", "right_ankle_link"),
    gains_source=(
        "gains: MuJoCo Playground H1 (kp 800 legs / 400 torso and arms, dampratio 1); pose: "
        "IsaacLab H1_CFG; torque limits: Menagerie h1.xml. Departure: the RL gains of "
        "unitree_rl_gym / IsaacLab (ankle kp 20-40) cannot hold the standing pose open loop "
        "(ankle stiffness below m g h = 500 N m/rad), which the standing check and a linear MPC "
        "without a balance policy both need. Kept for Flat-H1 by the gains "
        "pilot (docs/recipes/ppo.md, 'Which PD gains'; 3M steps each, last 20 iterations): "
        "stiff fall rate 0.00028 a step, tracking 0.669; h1_isaaclab 0.0038 (bound 0.0026), "
        "0.705"),
)

_G1_LEG = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
_G1_ARM = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll")
_G1_JOINTS = (
    tuple(f"left_{j}_joint" for j in _G1_LEG) + tuple(f"right_{j}_joint" for j in _G1_LEG)
    + ("waist_yaw_joint",)
    + tuple(f"left_{j}_joint" for j in _G1_ARM) + tuple(f"right_{j}_joint" for j in _G1_ARM)
)
# Menagerie g1.xml position actuators: kp 500, dampratio 1 (kd = MuJoCo's dampratio-1 values
# for the 23-DoF model at qpos0)
_G1_LEG_KD = (15.3, 18.5, 5.8, 9.1, 4.9, 4.5)
_G1_LEG_TAU = (88.0, 139.0, 88.0, 139.0, 50.0, 50.0)  # Menagerie actuatorfrcrange
G1 = RobotSpec(
    name="g1",
    display_name="Unitree G1 (23 DoF)",
    kind="humanoid",
    source=MenagerieSource("unitree_g1", "g1.xml"),
    base_body="pelvis",
    joints=_G1_JOINTS,
    default_pose=(-0.1, 0.0, 0.0, 0.3, -0.2, 0.0) * 2 + (0.0,)
    + (0.35, 0.18, 0.0, 0.87, 0.0) + (0.35, -0.18, 0.0, 0.87, 0.0),
    kp=(500.0,) * 23,
    kd=_G1_LEG_KD * 2 + (10.3,) + (11.4, 10.1, 7.5, 7.5, 4.6) * 2,
    torque_limit=_G1_LEG_TAU * 2 + (88.0,) + (25.0,) * 10,
    eps_fail={"flat": 0.10, "rough": 0.08},
    feet=("left_ankle_roll_link", "right_ankle_roll_link"),
    fall_height=0.4,
    removed_joints=(
        "waist_roll_joint", "waist_pitch_joint", "left_wrist_pitch_joint",
        "left_wrist_yaw_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint"),
    gains_source=(
        "gains: Menagerie g1.xml's own position servos (kp 500, dampratio 1); pose: "
        "unitree_rl_mjlab G1-23 default; torque limits: Menagerie actuatorfrcrange. Departure: "
        "the mjlab RL gains (ankle kp 28.5) cannot hold the standing pose open loop"),
    notes="Menagerie's 29-DoF G1 with six joints welded (Unitree's shipped 23-DoF set).",
)

# The humanoids under IsaacLab's RL gains (implicit actuators of H1_CFG and G1_CFG in
# isaaclab_assets, docs/references.md, "IsaacLab's velocity task"), the gains the paper's
# simulator runs.
# They cannot hold the standing pose on the PD alone (tests/test_env.py), so episodes start
# from the kinematic pose and a walking policy balances them. Which gains a humanoid suite
# uses is its PPO config's env.robot (the rule: docs/recipes/ppo.md, "Which PD gains").
H1_ISAACLAB = H1.with_gains(
    "h1_isaaclab",
    {r".*_hip_(yaw|roll)": (150.0, 5.0), r".*_hip_pitch|.*_knee|torso": (200.0, 5.0),
     r".*_ankle": (20.0, 4.0), r".*_(shoulder_.*|elbow)": (40.0, 10.0)},
    source="gains: IsaacLab H1_CFG (hip yaw/roll 150, hip pitch/knee/torso 200, kd 5; ankle "
           "20, kd 4; arms 40, kd 10); pose: IsaacLab H1_CFG; torque limits: Menagerie h1.xml "
           "(IsaacLab: 300, ankle 100)",
    display_name="Unitree H1 (IsaacLab gains)", stands_on_pd=False)
G1_ISAACLAB = G1.with_gains(
    "g1_isaaclab",
    {r".*_hip_(yaw|roll)_joint": (150.0, 5.0),
     r".*_(hip_pitch|knee)_joint|waist_yaw_joint": (200.0, 5.0),
     r".*_ankle_(pitch|roll)_joint": (20.0, 2.0),
     r".*_(shoulder_.*|elbow|wrist_roll)_joint": (40.0, 10.0)},
    source="gains: IsaacLab G1_CFG (the 37-DoF G1: hip yaw/roll 150, hip pitch/knee/torso 200, "
           "kd 5; feet 20, kd 2; arms 40, kd 10; its torso gains on the 23-DoF waist yaw); "
           "pose: unitree_rl_mjlab G1-23 default; torque limits: Menagerie actuatorfrcrange. "
           "Flat-G1's gains, by the 3M-step pilots (lab/checkpoints/ppo/flat-g1): "
           "fall rate 0.00074 a step against the stiff g1's 0.0064, tracking 0.755 against "
           "0.659",
    display_name="Unitree G1 (23 DoF, IsaacLab gains)", stands_on_pd=False)

ROBOTS: dict[str, RobotSpec] = {
    s.name: s for s in (GO2, A1, ANYMAL_D, H1, G1, H1_ISAACLAB, G1_ISAACLAB)}
