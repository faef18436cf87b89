"""A robot that tkoop does not ship, from its MuJoCo model file and a spec, nothing else.

    python examples/add_a_robot.py --steps 50

ANYmal C from MuJoCo Menagerie (MENAGERIE_ROOT, or any path given with --model): the spec
names the actuated joints in action order, the standing pose and the PD gains; tkoop adds
the position servos, sensors and ground, settles the standing pose (raising an error if
the robot cannot stand with these gains), and the batched LeggedEnv runs it.
"""

from __future__ import annotations

import argparse
import os

import torch
from torchrl.envs.utils import check_env_specs

from tkoop.envs import LeggedEnv
from tkoop.robots import FileSource, RobotSpec, register_robot

JOINTS = tuple(f"{leg}_{j}" for leg in ("LF", "RF", "LH", "RH") for j in ("HAA", "HFE", "KFE"))


def anymal_c_spec(model: str) -> RobotSpec:
    return RobotSpec(
        name="anymal_c", display_name="ANYbotics ANYmal C", kind="quadruped",
        source=FileSource(model), base_body="base", joints=JOINTS,
        default_pose=(0.0, 0.4, -0.8) * 2 + (0.0, -0.4, 0.8) * 2,  # legged_gym anymal_c
        kp=(80.0,) * 12, kd=(2.0,) * 12, torque_limit=(80.0,) * 12,  # as ANYmal D
        eps_fail={"flat": 0.18}, fall_height=0.25,
        gains_source="legged_gym anymal_c_flat_config (pose); ANYmal D gains of tkoop")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = os.path.join(os.environ.get("MENAGERIE_ROOT", "."),
                           "anybotics_anymal_c", "anymal_c.xml")
    parser.add_argument("--model", default=default)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    spec = register_robot(anymal_c_spec(args.model), overwrite=True)
    env = LeggedEnv(spec.name, num_envs=args.num_envs, seed=0)
    check_env_specs(env)
    td = env.reset()
    q0 = torch.as_tensor(spec.default_pose, dtype=torch.float32).expand(args.num_envs, -1)
    for _ in range(args.steps):  # hold the standing pose
        td = env.step(td.set("action", q0))["next"]
    height = float(td["state"][:, env.layout.slices()["base_height"]].mean())
    print(f"{spec.display_name}: state dim {env.layout.dim}, {spec.num_joints} joints, base "
          f"height after {args.steps} steps {height:.3f} m")
    env.close()


if __name__ == "__main__":
    main()
