"""How re-fitting the normaliser on D(j) moves the MPC cost: Q = I on the normalised state
weighs a physical error e on dimension i by (e / std_i)^2, so T(j)'s weight relative to
T(0)'s is (std_i(D(0)) / std_i(D(j)))^2. Per state block: min / median / max over its dims.

    python lab/pilots/flat-h1-balance/normaliser_weights.py runs/A0/incremental [h1]
"""

from __future__ import annotations

import json
import pathlib
import sys

import torch

from tkoop.rl import load_checkpoint
from tkoop.robots import get_robot_spec


def relative_weights(chain: pathlib.Path, robot: str = "h1") -> dict:
    models = sorted((chain / "models").glob("T[0-9].pt"), key=lambda p: int(p.stem[1:]))
    stds = [load_checkpoint(p)["state_dict"]["normalizer.std"].double() for p in models]
    layout = get_robot_spec(robot).state_layout
    if stds[0].numel() != layout.dim:
        layout = get_robot_spec(robot).layout("gravity")
    out = {}
    for j, std in enumerate(stds[1:], start=1):
        ratio = (stds[0] / std) ** 2
        out[f"T({j})"] = {name: [round(float(f(ratio[s])), 3)
                                 for f in (torch.min, torch.median, torch.max)]
                          for name, s in layout.slices().items()}
    return out


if __name__ == "__main__":
    here = pathlib.Path(__file__).resolve().parent
    chain = pathlib.Path(sys.argv[1])
    chain = chain if chain.is_absolute() else here / chain
    print(json.dumps(relative_weights(chain, *(sys.argv[2:3] or ["h1"]))))
