"""Left-right symmetry of a legged robot: the mirror maps of PPO's symmetry augmentation.

A walking robot reflected through its base's sagittal (x-z) plane, M = diag(1, -1, 1), is
another valid robot state, and the mirrored action is the right answer to it. Symmetry
augmentation (IsaacLab's ``G1FlatSymmetryPPORunnerCfg``, rsl_rl's ``symmetry_cfg``; Mittal
et al., ICRA 2024) adds every minibatch's mirror image to the PPO loss, and optionally a
mirror loss ||mu(M o) - M mu(o)||^2 on the actor's mean. Under the reflection:

- polar vectors in the base frame (linear velocity, projected gravity): v -> (v_x, -v_y, v_z);
- axial vectors (angular velocity): w -> (-w_x, w_y, -w_z);
- the command (v_x, v_y, w_z) -> (v_x, -v_y, -w_z);
- joints: q'_i = s_i q_{p(i)}, p pairing each left joint with its right one (by name:
  ``left_``/``right_``, ``FL``/``FR``, ``RL``/``RR``, ``LF``/``RF``, ``LH``/``RH``; a joint
  without a side, e.g. a torso, pairs with itself) and s_i = +-1: pitch axes keep their
  sign, roll and yaw axes flip. The signs are read off the model, not the names: s_i is the
  sign for which the mirrored forward kinematics of q0 + d e_{p(i)} equals that of
  q0 + s_i d e_i (:func:`joint_mirror`), and a model that is not symmetric is refused;
- the gait clock (two feet half a period apart, :mod:`tkoop.envs.gait`): mirroring swaps
  the feet, so the first foot's phase moves by a half: (sin, cos) -> (-sin, -cos).

Joint targets are mirrored as absolute values, which needs a symmetric default pose
(q0 = M q0, checked): then the residual ``a - q0`` and the target mirror alike.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from tkoop.errors import TkoopConfigError, TkoopModelError

_SIDES = [(r"^left_", "right_"), (r"^right_", "left_"), (r"^(F|R)L_", r"\1R_"),
          (r"^(F|R)R_", r"\1L_"), (r"^L(F|H)_", r"R\1_"), (r"^R(F|H)_", r"L\1_")]


def mirror_name(name: str) -> str:
    """The name of ``name``'s mirror image (itself when it has no side)."""
    for pattern, repl in _SIDES:
        if re.match(pattern, name):
            return re.sub(pattern, repl, name, count=1)
    return name


def _body_positions(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray
                    ) -> np.ndarray:
    """(2 nbody, 3): every body's frame origin and centre of mass (a joint at a leaf
    body's origin moves only its centre of mass)."""
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return np.concatenate([data.xpos, data.xipos])


def _subtree(model: mujoco.MjModel, body: int) -> list[int]:
    """``body`` and every body below it."""
    out = [body]
    for b in range(body + 1, model.nbody):  # MuJoCo orders bodies parents first
        if model.body_parentid[b] in out:
            out.append(b)
    return out


def joint_mirror(model: mujoco.MjModel, joints: tuple[str, ...], default_pose,
                 delta: float = 0.5, tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with q'_i = sign_i q_{perm_i} for the robot's actuated ``joints``.

    The base sits at the origin, upright; each joint of a pair moves by ``delta`` [rad] from
    the default pose, and the bodies it carries (frame origins and centres of mass) must
    match the mirror images of its partner's within ``tol`` [m] for one of the two signs,
    and clearly not for the other. Only the limbs are compared: sensors fixed to the trunk
    (ANYmal's cameras and lidar) need not be symmetric. Measured (best sign's error at
    ``delta`` 0.5 rad): ANYmal D's legs 0.3 mm, G1's waist 0.6 mm, H1's torso 4.9 mm
    (centres of mass slightly off the plane), which ``tol`` = 1 cm accepts: the
    augmentation treats them as symmetric."""
    names = list(joints)
    perm = np.array([names.index(mirror_name(n)) if mirror_name(n) in names else -1
                     for n in names])
    if (perm < 0).any():
        missing = [mirror_name(n) for n, p in zip(names, perm) if p < 0]
        raise TkoopModelError(f"no mirror joint for {missing}: the robot's joints do not "
                              "pair left with right")
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in
              range(model.nbody)]
    body_perm = np.array([bodies.index(mirror_name(b)) if mirror_name(b) in bodies else k
                          for k, b in enumerate(bodies)])
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    adr = model.jnt_qposadr[jids]
    carried = [_subtree(model, model.jnt_bodyid[j]) for j in jids]
    q0 = np.asarray(default_pose, dtype=np.float64)
    qpos = model.qpos0.copy()
    qpos[:7] = [0, 0, 1, 1, 0, 0, 0]
    qpos[adr] = q0
    data = mujoco.MjData(model)
    flip = np.array([1.0, -1.0, 1.0])

    def points(q: np.ndarray, rows: list[int], mirror: bool = False) -> np.ndarray:
        """Origins and centres of mass of bodies ``rows`` (their partners', reflected)."""
        x = _body_positions(model, data, q)
        rows = np.asarray(rows)
        if mirror:
            rows = body_perm[rows]
        return (x[np.concatenate([rows, rows + model.nbody])] * (flip if mirror else 1.0))

    sign = np.zeros(len(names))
    for i, p in enumerate(perm):
        moved = qpos.copy()
        moved[adr[p]] += delta
        target = points(moved, carried[i], mirror=True)
        errors = {}
        for s in (1.0, -1.0):
            candidate = qpos.copy()
            candidate[adr[i]] += s * delta
            errors[s] = float(np.abs(points(candidate, carried[i]) - target).max())
        s = min(errors, key=errors.get)
        if errors[-s] < max(10 * errors[s], 1e-4):  # the two signs look alike
            raise TkoopModelError(f"joint {names[i]} moves no body: its mirror sign cannot be "
                                  "read off the kinematics")
        if errors[s] > tol:
            raise TkoopModelError(f"joint {names[i]} has no mirror image in {names[p]} "
                                  f"(kinematics off by {errors[s]:.2g} m): the model is not "
                                  "left-right symmetric")
        sign[i] = s
    if np.abs(q0[perm] * sign - q0).max() > 1e-6:
        raise TkoopModelError("the default pose is not left-right symmetric: joint targets "
                              "cannot be mirrored as absolute values")
    limbs = sorted({b for rows in carried for b in rows})
    if np.abs(points(qpos, limbs, mirror=True) - points(qpos, limbs)).max() > tol:
        raise TkoopModelError("the robot's limbs at the default pose are not left-right "
                              "symmetric")
    return perm, sign


@dataclass
class RobotMirror:
    """The reflection of a policy observation and of a joint-target vector (module doc)
    for a robot with J actuated joints; ``gait``: the observation ends with the clock."""

    perm: torch.Tensor  # (J,) long
    sign: torch.Tensor  # (J,)
    gait: bool = False

    @classmethod
    def of(cls, env) -> RobotMirror:
        """The mirror of a :class:`tkoop.envs.LeggedEnv`'s robot and observation."""
        gait = env.cfg.gait is not None
        if gait and (len(env.spec.feet) != 2 or abs(env.cfg.gait.offset - 0.5) > 1e-9):
            raise TkoopConfigError("a mirrored gait clock needs two feet half a period apart "
                                   f"(feet {env.spec.feet}, offset {env.cfg.gait.offset})")
        perm, sign = joint_mirror(env.robot.model, env.spec.joints, env.spec.default_pose)
        return cls(torch.as_tensor(perm), torch.as_tensor(sign, dtype=torch.float32), gait)

    def joints(self, q: torch.Tensor) -> torch.Tensor:
        """(..., J) joint values (targets, positions, velocities) mirrored."""
        return q[..., self.perm] * self.sign.to(q)

    def observation(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., 12 + 3 J [+ 2]) policy observation (:class:`tkoop.envs.LeggedEnv`)."""
        j = len(self.perm)
        if obs.shape[-1] != 12 + 3 * j + (2 if self.gait else 0):
            raise TkoopConfigError(f"an observation of {obs.shape[-1]} dims does not fit a "
                                   f"robot with {j} joints (gait clock: {self.gait})")
        polar = obs.new_tensor([1.0, -1.0, 1.0])
        blocks = [obs[..., 0:3] * polar, obs[..., 3:6] * -polar, obs[..., 6:9] * polar,
                  obs[..., 9:12] * obs.new_tensor([1.0, -1.0, -1.0])]
        blocks += [self.joints(obs[..., 12 + k * j:12 + (k + 1) * j]) for k in range(3)]
        if self.gait:
            blocks.append(-obs[..., 12 + 3 * j:])
        return torch.cat(blocks, -1)

    def batch(self, td: TensorDictBase) -> TensorDictBase:
        """A PPO minibatch's mirror image: ``observation``, ``action`` and the collecting
        policy's ``loc`` mirrored, its ``scale`` permuted; advantages, value targets and
        log-probabilities stay (the mirrored action is as likely under the mirrored
        observation for a symmetric policy)."""
        out = td.clone(recurse=False)
        out.set("observation", self.observation(td["observation"]))
        for key in ("action", "loc"):
            if key in td.keys():
                out.set(key, self.joints(td[key]))
        if "scale" in td.keys():
            out.set("scale", td["scale"][..., self.perm])
        return out


def mirror_loss(actor, mirror: RobotMirror, observation: torch.Tensor) -> torch.Tensor:
    """rsl_rl's mirror loss: mean over samples and joints of (mu(M o) - M mu(o))^2 [rad^2],
    mu the actor's mean joint targets, the target M mu(o) held fixed (no gradient)."""
    n = observation.shape[0]
    both = torch.cat([observation, mirror.observation(observation)])
    loc = actor.get_dist(TensorDict(observation=both, batch_size=[2 * n])).base_dist.loc
    return (loc[n:] - mirror.joints(loc[:n]).detach()).pow(2).mean()
