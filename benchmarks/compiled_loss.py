"""The k-step loss (Eq. 6) eager against ``torch.compile``: the same training step, the
same minibatches, side by side in one run.

    python benchmarks/compiled_loss.py                    # n 384, the configs' batch of 100
    python benchmarks/compiled_loss.py --threads 2 --steps 40

Both sides start from one KoopmanModel's weights and train on the same slice-replay
minibatches of synthetic Go2-sized trajectories (``koopman_train.synthetic_dataset``). The
compiled side wraps ``KoopmanKStepLoss.forward`` in ``torch.compile`` (inductor, the
default); its compile time is the first step's, reported apart. Checked before timing: on
the first minibatch, both sides' losses and gradients agree to ``--tol`` (float32).
Rates are transitions (windows x horizon) per second over ``--steps`` timed steps, the
median of ``--repeats`` alternating chunks. Prints JSON last (``ratio`` = compiled / eager).
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
import time

import numpy as np
import torch
from koopman_train import synthetic_dataset

from tkoop.models import KoopmanModel
from tkoop.objectives import KoopmanKStepLoss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--latent", type=int, default=384)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--steps", type=int, default=20, help="timed steps a chunk")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--tol", type=float, default=1e-4)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ds = synthetic_dataset(tempfile.mkdtemp(), 400, 101)
    torch.manual_seed(0)
    eager_model = KoopmanModel(35, 12, args.latent)
    compiled_model = copy.deepcopy(eager_model)
    eager_loss = KoopmanKStepLoss(eager_model)
    compiled_loss = KoopmanKStepLoss(compiled_model)
    compiled_forward = torch.compile(compiled_loss.forward)
    buffer = ds.replay_buffer(args.horizon + 1, args.batch,
                              generator=torch.Generator().manual_seed(1))
    batches = [buffer.sample() for _ in range(args.steps)]

    def total(out) -> torch.Tensor:
        return out["loss_linear"] + out["loss_recon"]

    # agreement on the first minibatch: losses and every parameter's gradient
    start = time.perf_counter()
    c = total(compiled_forward(batches[0]))
    c.backward()
    compile_seconds = time.perf_counter() - start
    e = total(eager_loss(batches[0]))
    e.backward()
    grad_dev = max(float((p.grad - q.grad).abs().max() / (q.grad.abs().max() + 1e-12))
                   for p, q in zip(compiled_model.parameters(), eager_model.parameters()))
    loss_dev = float((c - e).detach().abs() / e.detach().abs())
    if loss_dev > args.tol or grad_dev > args.tol:
        raise SystemExit(f"compiled and eager disagree: loss {loss_dev:.2e}, gradients "
                         f"{grad_dev:.2e} (relative; tolerance {args.tol:g})")
    optimizers = {name: torch.optim.Adam(m.parameters(), lr=1e-3)
                  for name, m in (("eager", eager_model), ("compiled", compiled_model))}
    forwards = {"eager": eager_loss, "compiled": compiled_forward}

    def chunk(name: str) -> float:
        opt, forward = optimizers[name], forwards[name]
        start = time.perf_counter()
        for td in batches:
            loss = total(forward(td))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return len(batches) * args.batch * args.horizon / (time.perf_counter() - start)

    chunk("eager"), chunk("compiled")  # warm-up (the compiled side's backward graph too)
    rates: dict[str, list[float]] = {"eager": [], "compiled": []}
    for _ in range(args.repeats):
        for name in rates:
            rates[name].append(chunk(name))
    eager, compiled = (float(np.median(rates[k])) for k in ("eager", "compiled"))
    print(json.dumps({"benchmark": "compiled_loss", "latent_dim": args.latent,
                      "batch_slices": args.batch, "horizon": args.horizon,
                      "threads": args.threads, "compile_seconds": compile_seconds,
                      "loss_rel_deviation": loss_dev, "grad_rel_deviation": grad_dev,
                      "eager_transitions_per_s": eager, "compiled_transitions_per_s": compiled,
                      "ratio": compiled / eager}))


if __name__ == "__main__":
    main()
