"""DKRL's k-step rollout: ``LocalKoopmanModel.rollout`` (per-step boolean masks, a gather
and a scatter per cluster and step) against a candidate that sorts the rows by cluster once
and multiplies contiguous slices each step.

    python benchmarks/dkrl_rollout.py                     # Go2 size: n 384, K 5, batch 1024
    python benchmarks/dkrl_rollout.py --batch 256 --threads 1

Forward and backward of a weighted sum of the predictions, after a warm-up; median of
``--repeats``. Prints JSON last: seconds of each, their ratio and the largest difference
of the predictions. Measured on 2 idle cores at one thread the candidate is not faster
(0.84-1.12x, median 0.90 over eight runs at batch 100; 1.0-1.08x at 1024), so the model
keeps its masks.
"""

from __future__ import annotations

import argparse
import json

import torch
from mpc_solvers import timed

from tkoop.models import LocalKoopmanModel


def sliced_rollout(model: LocalKoopmanModel, z0: torch.Tensor, actions: torch.Tensor,
                   clusters: torch.Tensor) -> torch.Tensor:
    """The candidate: rows sorted by cluster once, contiguous slices each step, the rows
    put back in their order at the end."""
    order = torch.argsort(clusters, stable=True)
    counts = torch.bincount(clusters, minlength=model.num_clusters).tolist()
    spans = [(c, sum(counts[:c]), sum(counts[:c + 1])) for c in range(model.num_clusters)
             if counts[c]]
    z, u, out = z0[order], actions[order], []
    for h in range(actions.shape[1]):
        z = torch.cat([z[a:b] @ model.A_k[c].T + u[a:b, h] @ model.B_k[c].T
                       for c, a, b in spans])
        out.append(z)
    return torch.stack(out, 1)[torch.argsort(order)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--clusters", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = LocalKoopmanModel(35, 12, 384, hidden=256, blocks=3, num_clusters=args.clusters)
    model.gmm.fit(torch.randn(4096, 35), seed=0)
    x0_bar = torch.randn(args.batch, 35)
    actions = torch.randn(args.batch, args.horizon, 12)
    clusters = model.cluster(x0_bar)
    z0 = model.encode_normalized(x0_bar).detach().requires_grad_(True)
    weights = torch.randn(args.batch, args.horizon, 384)

    def step(rollout) -> torch.Tensor:
        model.zero_grad(set_to_none=True)
        z0.grad = None
        pred = rollout()
        (weights * pred).sum().backward()
        return pred

    masked = lambda: model.rollout(z0, actions, x0_bar)
    sliced = lambda: sliced_rollout(model, z0, actions, clusters)
    deviation = float((sliced() - masked()).abs().max())
    _, t_sliced = timed(lambda: step(sliced), args.repeats)
    _, t_masked = timed(lambda: step(masked), args.repeats)
    print(json.dumps({"benchmark": "dkrl_rollout", "batch": args.batch, "horizon": args.horizon,
                      "clusters": args.clusters, "threads": args.threads,
                      "sliced_s": t_sliced, "masked_s": t_masked,
                      "speedup_over_masked": t_masked / t_sliced,
                      "max_deviation": deviation}))


if __name__ == "__main__":
    main()
