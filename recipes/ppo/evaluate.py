"""Evaluates a walking policy: deterministic actions, fresh random commands held for the run.

    python recipes/ppo/evaluate.py                       # the committed Flat-Go2 policy
    python recipes/ppo/evaluate.py --checkpoint runs/ppo/flat-go2/policy.pt --num-envs 256
    python recipes/ppo/evaluate.py --checkpoint checkpoints/ppo/flat-h1/policy.pt --standing

Prints one JSON line last: survival_rate (robots that never fall), vx_mae, vy_mae
[m/s] and yaw_rate_mae [rad/s] between command and measured base-frame velocity, each
with its 95 % interval ``<name>_ci`` (Wilson for the survival rate, a bootstrap over
robots for the errors), so a policy can be judged against a bar beyond the noise, and
``vx_by_command``, the v_x figures per 0.4 m/s bin of the commanded v_x (where a policy
misses: backward, fast).
``--standing``: every command zero and no heading controller, so the errors are the drift of
a robot asked to stand (the humanoids stand under their policy, not on the PD alone).
``--start``: ``policy`` (default) starts the robots as the policy's training env did, its
``env.reset`` noise included; ``standing`` from the standing pose, yawed at random, without
that noise (one start distribution for policies trained with different resets). The
result's ``reset`` says which was used.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re

from tkoop.errors import TkoopConfigError
from tkoop.experiment import EvaluateArgs, check_config
from tkoop.experiment.recipe_configs import missing_input
from tkoop.options import TERRAINS

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "checkpoints" / "ppo" / "flat-go2" / "policy.pt"


def check_inputs(args: argparse.Namespace) -> None:
    """The arguments against :class:`tkoop.experiment.EvaluateArgs` (the error names each
    flag as typed, ``--num-envs``) and the checkpoint's existence, before torch is loaded."""
    try:
        check_config(vars(args), EvaluateArgs)
    except TkoopConfigError as error:  # argparse's dest names back to the flags
        names = "|".join(vars(args))
        raise TkoopConfigError(re.sub(rf"(?<![\w-])({names})(?= = )",
                                      lambda m: "--" + m.group(1).replace("_", "-"),
                                      str(error).replace("bad config", "bad arguments", 1))
                               ) from None
    if not pathlib.Path(args.checkpoint).is_file():
        raise missing_input("--checkpoint", args.checkpoint,
                            pathlib.Path(args.checkpoint).resolve(), "walking policy",
                            "give a policy.pt that recipes/ppo/train.py wrote")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT))
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=12345, help="commands and start states")
    parser.add_argument("--terrain", choices=TERRAINS, default=None,
                        help="ground to evaluate on (default: the one the policy trained on)")
    parser.add_argument("--start", choices=("policy", "standing"), default="policy",
                        help="start states: the policy's training resets, or the standing "
                             "pose without their noise")
    parser.add_argument("--standing", action="store_true",
                        help="zero command for every robot (v = 0, yaw rate = 0)")
    args = parser.parse_args(argv)
    check_inputs(args)  # before torch, TorchRL or MuJoCo are imported
    import torch

    from tkoop.data.dataset import file_sha256
    from tkoop.rl.ppo import evaluate_walking, load_walking_policy, make_env

    torch.set_num_threads(2)
    actor, blob = load_walking_policy(args.checkpoint)
    env_cfg = dict(blob["config"]["env"])
    env_cfg["max_episode_steps"] = args.steps + 1  # no time-out inside the evaluation
    if args.terrain is not None:
        env_cfg["terrain"] = args.terrain
    if args.start == "standing":  # drop the training resets' noise, keep the yaw range
        yaw = dict(env_cfg.get("reset") or {}).get("base_yaw_range")
        env_cfg["reset"] = {} if yaw is None else {"base_yaw_range": yaw}
    if args.standing:
        env_cfg["command"] = {**dict(env_cfg.get("command", {})), "standing_fraction": 1.0,
                              "heading_command": False}
    env = make_env(env_cfg, num_envs=args.num_envs, seed=args.seed, resample_interval_s=None)
    result = evaluate_walking(actor, env, steps=args.steps, seed=args.seed)
    env.close()
    path = pathlib.Path(args.checkpoint).resolve()
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    # the hash ties the figures to the file, whatever it is later renamed or moved to
    result.update(checkpoint=str(shown), checkpoint_sha256=file_sha256(path),
                  frames=blob.get("frames"), robot=env_cfg["robot"],
                  terrain=env_cfg.get("terrain", "flat"), standing=args.standing,
                  reset=dict(env_cfg.get("reset") or {}))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
