"""Left-right symmetry (tkoop.rl.symmetry): the mirror maps checked against MuJoCo itself.

The strongest check of every sign at once: simulate a state and its mirror image side by
side, apply an action and its mirror image, and compare the observations the env reports.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from tkoop.envs.gait import GaitConfig, clock_observation, foot_phases
from tkoop.errors import TkoopConfigError, TkoopModelError
from tkoop.rl.symmetry import RobotMirror, joint_mirror, mirror_name
from tkoop.robots import get_robot_spec, load_robot
from tkoop.tracking import make_tracking_env


def _mirror_free_joint(qpos: torch.Tensor, qvel: torch.Tensor, mirror: RobotMirror,
                       qpos_adr, dof_adr) -> tuple[torch.Tensor, torch.Tensor]:
    """The reflection y -> -y of MuJoCo's state: base position and linear velocity polar,
    quaternion (w, x, y, z) -> (w, -x, y, -z), angular velocity axial, joints mirrored."""
    qpos, qvel = qpos.clone(), qvel.clone()
    qpos[1] *= -1
    qpos[3:7] *= torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=qpos.dtype)
    qvel[0:3] *= torch.tensor([1.0, -1.0, 1.0], dtype=qvel.dtype)
    qvel[3:6] *= torch.tensor([-1.0, 1.0, -1.0], dtype=qvel.dtype)
    qpos[qpos_adr] = mirror.joints(qpos[qpos_adr])
    qvel[dof_adr] = mirror.joints(qvel[dof_adr])
    return qpos, qvel


# measured: go2 4e-4 / 3e-4, h1 4e-3 / 1.2e-2, g1 2e-3, against 0.7-6 for the observations
# left unmirrored; what remains is the models' own asymmetry (H1's torso and G1's waist
# carry their centres of mass a few mm off the plane), a wrong sign costs 0.1 or more
@pytest.mark.parametrize("robot,height,steps,tol", [
    ("go2", 2.0, 3, 1e-3), ("h1", 3.0, 3, 1e-2), ("g1", 3.0, 3, 5e-3),  # in the air
    ("go2", None, 10, 1e-3), ("h1", None, 10, 3e-2)])  # standing, contacts included
def test_the_mirrored_state_and_action_give_the_mirrored_observation(robot, height, steps,
                                                                     tol) -> None:
    """Robot 1 starts as robot 0's mirror image (tilted, moving, joints off the pose, a
    command with v_y and a heading) and gets the mirror of robot 0's actions: at reset and
    after each step its observation equals the mirror of robot 0's, in the air (dynamics
    and PD) and standing (contacts too)."""
    env = make_tracking_env(robot, 2, steps=50)
    mirror = RobotMirror.of(env)
    generator = torch.Generator().manual_seed(3)
    j = len(env.spec.joints)
    qpos = torch.as_tensor(env.robot.standing_qpos, dtype=torch.float64).clone()
    qvel = torch.zeros(env.robot.model.nv, dtype=torch.float64)
    qpos[0:2] = torch.tensor([0.3, 0.2], dtype=torch.float64)
    if height is not None:
        qpos[2] = height
        tilt = torch.tensor([math.cos(0.1), math.sin(0.1) * 0.6, math.sin(0.1) * 0.8, 0.0],
                            dtype=torch.float64)
        qpos[3:7] = tilt / tilt.norm()
        qvel[0:6] = torch.rand(6, generator=generator, dtype=torch.float64) - 0.5
    qpos_adr, dof_adr = torch.as_tensor(env.robot.qpos_adr), torch.as_tensor(env.robot.dof_adr)
    qpos[qpos_adr] += 0.1 * (torch.rand(j, generator=generator, dtype=torch.float64) - 0.5)
    qvel[dof_adr] = torch.rand(j, generator=generator, dtype=torch.float64) - 0.5
    mqpos, mqvel = _mirror_free_joint(qpos, qvel, mirror, qpos_adr, dof_adr)
    command = torch.tensor([[0.6, 0.3, 0.7], [0.6, -0.3, -0.7]])  # (v_x, v_y, heading)
    td = env.reset(TensorDict(qpos=torch.stack([qpos, mqpos]), qvel=torch.stack([qvel, mqvel]),
                              command=command, batch_size=[2]), set_state=True)
    q0 = torch.as_tensor(env.spec.default_pose, dtype=torch.float32)
    errors = [float((mirror.observation(td["observation"][0]) - td["observation"][1]).abs()
                    .max())]
    for _ in range(steps):
        action = q0 + 0.2 * (torch.rand(j, generator=generator) - 0.5)
        td = env.step(td.set("action", torch.stack([action, mirror.joints(action)])))["next"]
        obs = td["observation"]
        errors.append(float((mirror.observation(obs[0]) - obs[1]).abs().max()))
    env.close()
    assert max(errors) < tol, errors
    # and the map is not trivially right: the unmirrored observations differ
    assert float((obs[0] - obs[1]).abs().max()) > 0.5


def test_joint_signs_read_off_the_models() -> None:
    """Roll and yaw axes flip, pitch axes keep; left pairs with right; the trunk's joints
    pair with themselves (the names are only used for pairing, the signs come from the
    kinematics)."""
    expect = {"go2": {"FL_hip_joint": ("FR_hip_joint", -1), "RR_calf_joint": ("RL_calf_joint", 1),
                      "FR_thigh_joint": ("FL_thigh_joint", 1)},
              "anymal_d": {"LF_HAA": ("RF_HAA", -1), "RH_KFE": ("LH_KFE", 1)},
              "h1": {"left_hip_yaw": ("right_hip_yaw", -1), "left_hip_roll": ("right_hip_roll", -1),
                     "right_knee": ("left_knee", 1), "torso": ("torso", -1),
                     "left_shoulder_pitch": ("right_shoulder_pitch", 1)},
              "g1": {"left_ankle_roll_joint": ("right_ankle_roll_joint", -1),
                     "left_wrist_roll_joint": ("right_wrist_roll_joint", -1),
                     "waist_yaw_joint": ("waist_yaw_joint", -1),
                     "left_ankle_pitch_joint": ("right_ankle_pitch_joint", 1)}}
    for robot, joints in expect.items():
        spec = get_robot_spec(robot)
        perm, sign = joint_mirror(load_robot(spec).model, spec.joints, spec.default_pose)
        names = list(spec.joints)
        for name, (partner, s) in joints.items():
            i = names.index(name)
            assert names[perm[i]] == partner and sign[i] == s, (robot, name)
        assert sorted(perm.tolist()) == list(range(len(names)))  # a permutation
    assert mirror_name("LH_HFE") == "RH_HFE" and mirror_name("pelvis") == "pelvis"


def test_mirroring_twice_is_the_identity_and_bad_input_is_refused() -> None:
    env = make_tracking_env("go2", 1, steps=5)
    mirror = RobotMirror.of(env)
    obs = torch.randn(7, 48)
    assert torch.equal(mirror.observation(mirror.observation(obs)), obs)
    batch = TensorDict(observation=obs, action=torch.randn(7, 12), loc=torch.randn(7, 12),
                       scale=torch.rand(7, 12), advantage=torch.randn(7, 1), batch_size=[7])
    twice = mirror.batch(mirror.batch(batch))
    assert all(torch.equal(twice[k], batch[k]) for k in batch.keys())
    once = mirror.batch(batch)
    assert torch.equal(once["advantage"], batch["advantage"])
    assert torch.equal(once["scale"], batch["scale"][:, mirror.perm])
    with pytest.raises(TkoopConfigError, match="50 dims"):
        mirror.observation(torch.randn(3, 50))
    with pytest.raises(TkoopModelError, match="no mirror joint"):
        joint_mirror(env.robot.model, ("FL_hip_joint", "FL_thigh_joint"), (0.0, 0.0))
    env.close()


def test_the_gait_clock_of_the_mirror_is_half_a_period_on() -> None:
    """Swapping the feet of a two-foot clock (offset 1/2) is the clock half a period later:
    the feet's phases swap and the observed (sin, cos) changes sign."""
    cfg = GaitConfig(period_s=0.8, offset=0.5)
    dt = 0.02
    steps = torch.arange(0, 80)
    now, later = foot_phases(steps, dt, cfg), foot_phases(steps + 20, dt, cfg)  # 20 x 0.02 s
    circular = (now[:, [1, 0]] - later + 0.5).remainder(1.0) - 0.5
    assert float(circular.abs().max()) < 1e-5
    assert torch.allclose(-clock_observation(now), clock_observation(later), atol=1e-5)


def test_the_mirror_loss_makes_an_actor_symmetric() -> None:
    """Adam on the mirror loss alone (random observations of the H1 layout, clock included)
    drives it 50-fold down in 50 steps from a randomly initialised actor (measured: 116-fold;
    alone, with its target held, it later drifts as Adam's steps stay unit-sized near zero:
    in PPO it is one term beside the others)."""
    from tkoop.envs.gait import GaitConfig as Gait
    from tkoop.policies import make_walking_actor_critic
    from tkoop.rl.symmetry import mirror_loss

    env = make_tracking_env("h1", 1, steps=5)
    env.cfg.gait = Gait()
    mirror = RobotMirror.of(env)
    torch.manual_seed(0)
    actor, _, _ = make_walking_actor_critic(12 + 3 * 19 + 2, env.spec.default_pose, init_std=1.0)
    env.close()
    obs = torch.randn(256, 12 + 3 * 19 + 2)
    optimizer = torch.optim.Adam(actor.parameters(), lr=1e-3)
    losses = []
    for _ in range(51):
        loss = mirror_loss(actor, mirror, obs)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] / 50, (losses[0], losses[-1])
