"""Which part of R-hat's start noise topples a humanoid (docs/diagnosis/humanoid-mpc.md).

    python lab/scripts/diagnose_humanoid_falls.py --config flat-g1 --controller ppo --robots 512
    python lab/scripts/diagnose_humanoid_falls.py --config flat-g1 \\
        --controller results/flat-g1/cpu/seed0/runs/incremental/models/T1.pt

Tracks the first ``--robots`` increment windows of a reproduction's suite (plain protocol,
R-hat, as the reproduction does) with ``--controller`` (``replay``, ``ppo`` or a Koopman
model checkpoint) and splits the robots by the noise R-hat put on their start state
(R-hat - R at the start index): the base height noise [m] in three bins, and the mean
absolute noise on the policy's leg joints [rad] by tercile. Per bin: the share of robots
that fell (base below the spec's fall height or tilted past 60 degrees) with its Wilson 95 %
interval, and the median first fall step. ``--noise-on`` keeps R-hat's noise on some state
blocks only (the start and the tracked windows), to ask which of them topples the robot.
Nothing is tuned on it.
Prints one JSON line last.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import torch

ROOT = pathlib.Path(__file__).resolve().parents[2]
from tkoop.experiment.chains import load_reproduce_config, runner_for, suite_of  # noqa: E402
from tkoop.methods import load_model  # noqa: E402
from tkoop.metrics import wilson_interval  # noqa: E402
from tkoop.rl import load_checkpoint  # noqa: E402
from tkoop.rl.ppo import policy_joints  # noqa: E402
from tkoop.robots import get_robot_spec  # noqa: E402
from tkoop.tracking import ppo_controller, replay_controller  # noqa: E402


def fall_share(fell: torch.Tensor, first: torch.Tensor) -> dict:
    n, k = int(fell.numel()), int(fell.sum())
    if n == 0:  # an empty bin (e.g. no noise on that block)
        return {"robots": 0, "fell": None, "fell_ci": None, "median_first_fall_step": None}
    low, high = wilson_interval(k, n)
    median = float(first[fell].double().median()) if k else None
    return {"robots": n, "fell": k / max(n, 1), "fell_ci": [low, high],
            "median_first_fall_step": median}


def noise_mask(block: str, slices: dict, legs: torch.Tensor, joints: int, dim: int
               ) -> torch.Tensor:
    """The state entries of ``block``: a state-layout block (``joint_pos``, ``joint_vel``,
    ``base_height``, ``base_lin_vel``, ``base_ang_vel``) or ``leg_pos`` / ``held_pos`` (the
    joint positions the policy drives / the PD holds)."""
    mask = torch.zeros(dim, dtype=torch.bool)
    if block in ("leg_pos", "held_pos"):
        driven = torch.zeros(joints, dtype=torch.bool)
        driven[legs] = True
        mask[slices["joint_pos"]] = driven if block == "leg_pos" else ~driven
    elif block in slices:
        mask[slices[block]] = True
    else:
        raise SystemExit(f"--noise-on: unknown block {block!r}; one of {sorted(slices)}, "
                         f"leg_pos, held_pos")
    return mask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="flat-g1", help="a reproduction config")
    parser.add_argument("--controller", default="ppo", help="replay, ppo or a model .pt")
    parser.add_argument("--robots", type=int, default=512)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--noise-on", default="", help="comma-separated state blocks that keep "
                        "R-hat's noise (the others start clean): a diagnostic, not the protocol")
    parser.add_argument("overrides", nargs="*", help="reproduction config overrides")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_reproduce_config(args.config, ["seed=0", *args.overrides])
    cfg.progress = False
    suite = suite_of(cfg)
    model, controller = None, None
    if args.controller == "replay":
        controller = replay_controller
    elif args.controller == "ppo":
        controller = ppo_controller.from_checkpoint(str(ROOT / cfg.policy))
    else:
        model = load_model(load_checkpoint(args.controller)).eval()
    refs = suite.increment_refs[:args.robots]
    spec = get_robot_spec(suite.robot)
    sl = spec.state_layout.slices()
    legs = policy_joints(load_checkpoint(str(ROOT / cfg.policy))["config"])
    legs = torch.as_tensor(legs if legs is not None else range(spec.num_joints))
    if args.noise_on:  # keep R-hat's noise on these state blocks only (a diagnostic)
        keep = torch.zeros(refs["state"].shape[-1], dtype=torch.bool)
        for block in args.noise_on.split(","):
            keep |= noise_mask(block, sl, legs, spec.num_joints, keep.numel())
        refs = refs.clone()
        refs.set("state_noisy", torch.where(keep, refs["state_noisy"], refs["state"]))
    runner = runner_for(cfg, suite, "incremental")
    out = runner.track(model, refs, 0.0, controller)
    steps = int(cfg.tracking.steps)
    first = out.fallen_at
    fell = first < steps
    start = int(cfg.tracking.start_index)
    noise = refs["state_noisy"][:, start] - refs["state"][:, start]
    height = noise[:, sl["base_height"]].squeeze(-1)
    joints = noise[:, sl["joint_pos"]][:, legs].abs().mean(-1)
    result = {"controller": args.controller, "suite": str(cfg.suite), "robots": len(refs),
              "noise_on": args.noise_on or "every state entry (the protocol)",
              "all": fall_share(fell, first), "base_height_noise_m": {},
              "leg_joint_noise_rad_terciles": {}}
    for name, mask in (("< -0.025", height < -0.025),
                       ("[-0.025, 0.025]", height.abs() <= 0.025),
                       ("> 0.025", height > 0.025)):
        result["base_height_noise_m"][name] = fall_share(fell[mask], first[mask])
    edges = torch.quantile(joints.double(), torch.tensor([1 / 3, 2 / 3], dtype=torch.float64))
    bins = torch.bucketize(joints.double(), edges)
    for b in range(3):
        mask = bins == b
        label = f"tercile {b + 1} (mean |noise| {float(joints[mask].mean()):.4f})"
        result["leg_joint_noise_rad_terciles"][label] = fall_share(fell[mask], first[mask])
    print(json.dumps(result))


if __name__ == "__main__":
    main()
