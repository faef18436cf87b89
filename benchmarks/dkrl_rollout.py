"""DKRL's k-step rollout: rows sorted by cluster once (contiguous slices each step, what
``LocalKoopmanModel.rollout`` does) against the former per-step boolean masks (a gather and
a scatter per cluster and step, ``LocalKoopmanModel._step_clusters`` applied H times).

    python benchmarks/dkrl_rollout.py                     # Go2 size: n 384, K 5, batch 1024
    python benchmarks/dkrl_rollout.py --batch 256 --threads 1

Forward and backward of a weighted sum of the predictions, after a warm-up; median of
``--repeats``. Prints JSON last: seconds of each, their ratio and the largest difference
of the predictions.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from tkoop.models import LocalKoopmanModel


def masked_rollout(model: LocalKoopmanModel, z0: torch.Tensor, actions: torch.Tensor,
                   clusters: torch.Tensor) -> torch.Tensor:
    z, out = z0, []
    for h in range(actions.shape[1]):
        z = model._step_clusters(z, actions[:, h], clusters)
        out.append(z)
    return torch.stack(out, 1)


def seconds(run, repeats: int) -> float:
    run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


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

    sliced = lambda: model.rollout(z0, actions, x0_bar)
    masked = lambda: masked_rollout(model, z0, actions, clusters)
    deviation = float((sliced() - masked()).abs().max())
    t_sliced = seconds(lambda: step(sliced), args.repeats)
    t_masked = seconds(lambda: step(masked), args.repeats)
    print(json.dumps({"benchmark": "dkrl_rollout", "batch": args.batch, "horizon": args.horizon,
                      "clusters": args.clusters, "threads": args.threads,
                      "sliced_s": t_sliced, "masked_s": t_masked,
                      "speedup_over_masked": t_masked / t_sliced,
                      "max_deviation": deviation}))


if __name__ == "__main__":
    main()
