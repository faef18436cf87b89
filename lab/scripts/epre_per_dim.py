"""One-step prediction error per state dimension, beside the persistence predictor x+ = x.

    python lab/scripts/epre_per_dim.py results/flat-go2/cpu/seed0/runs/incremental/models/T0.pt

E_pre(1) averages 35 dimensions; this splits it, in the units of D(0)'s normalisation (the
units of E_pre(k) in the reproduction), on held-out D(0) trajectories (the split of
``--seed``), so a dimension the model predicts worse than "nothing changes" shows.
"""

from __future__ import annotations

import argparse

import torch

from tkoop.data import TrajectoryDataset
from tkoop.methods import dataset_statistics, load_model
from tkoop.models.koopman import StateNormalizer
from tkoop.rl import load_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("--data", default="data/flat-go2/cpu/initial")
    parser.add_argument("--held-out", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trajectories", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = TrajectoryDataset.load(args.data, verify=False)
    train_ids, held = data.split_ids(args.held_out, seed=args.seed)
    stats = dataset_statistics(data, train_ids)
    norm = StateNormalizer(stats["state_mean"], stats["state_std"])
    trajs = data.trajectories(held[:args.trajectories])
    x = torch.stack([t["state"] for t in trajs])
    u = torch.stack([t["action"] for t in trajs])
    model = load_model(load_checkpoint(args.model)).eval()
    n = x.shape[-1]
    with torch.no_grad():
        x0, x1 = x[:, :-1].reshape(-1, n), x[:, 1:].reshape(-1, n)
        pred = model.predict_states(x0, u[:, :-1].reshape(-1, 1, u.shape[-1]))[:, 0]
        e_model = (norm.normalize(pred) - norm.normalize(x1)).abs().mean(0)
        e_persist = (norm.normalize(x0) - norm.normalize(x1)).abs().mean(0)
    names = [f"{name}[{i}]" for name, size in data.meta.state_layout["fields"]
             for i in range(size)]
    print("| dim | model | persistence |\n|---|---|---|")
    for name, a, b in zip(names, e_model.tolist(), e_persist.tolist()):
        print(f"| {name} | {a:.3f} | {b:.3f}{' (better)' if b < a else ''} |")
    print(f"| mean (E_pre(1)) | {float(e_model.mean()):.4f} | {float(e_persist.mean()):.4f} |")


if __name__ == "__main__":
    main()
