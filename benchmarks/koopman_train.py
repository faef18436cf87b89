"""Koopman training step: tkoop (slice replay + KoopmanKStepLoss + Adam) against a plain
PyTorch loop of the same model and batch (windows pre-cut in RAM, Eq. 6 written inline).

    python benchmarks/koopman_train.py --latent 384 --batch 256 --horizon 16 --repeats 6

Both sides train their own copy of the same KoopmanModel (n' = 35, m = 12, ResNet 256 x 3)
on the same synthetic trajectories, in alternating chunks; each side's rate is the median
over its chunks. The last line is JSON with transitions/s of both and ``ratio``
(tkoop / plain, target >= 0.9).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict

from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.models import KoopmanModel
from tkoop.objectives import KoopmanKStepLoss


def synthetic_dataset(path: str, trajectories: int, length: int) -> TrajectoryDataset:
    g = torch.Generator().manual_seed(0)
    td = TensorDict(state=torch.randn(trajectories, length, 35, generator=g).cumsum(1) * 0.05,
                    action=torch.randn(trajectories, length, 12, generator=g),
                    batch_size=[trajectories, length])
    meta = DatasetMeta(kind="initial", robot="synthetic", terrain="none",
                       state_layout={"dim": 35}, action_dim=12)
    ds = TrajectoryDataset.create(path, meta, td[0, 0], capacity=td.numel())
    ds.extend(td)
    return ds


def plain_loss(model: KoopmanModel, x: torch.Tensor, u: torch.Tensor, gamma: float = 0.99,
               alpha: float = 0.1) -> torch.Tensor:
    """Eq. 6 in plain PyTorch."""
    x_bar = (x - model.normalizer.mean) / model.normalizer.std
    z_true = torch.cat([x_bar, model.lift_net(x_bar)], -1)
    z, total = z_true[:, 0], 0.0
    horizon = x.shape[1] - 1
    for h in range(1, horizon + 1):
        z = z @ model.A.weight.T + u[:, h - 1] @ model.B.weight.T
        err = (z - z_true[:, h]).square().sum(-1) + alpha * (
            z[:, :35] - x_bar[:, h]).square().sum(-1)
        total = total + gamma ** h * err.mean()
    return total / horizon


def tkoop_training(ds: TrajectoryDataset, latent: int, batch: int, horizon: int,
                   seed: int = 0) -> tuple[KoopmanModel, Callable[[], None]]:
    """(the model, one optimizer step of tkoop's training: a slice-replay minibatch of
    ``batch`` windows of horizon + 1 steps, Eq. 6 by KoopmanKStepLoss, Adam at 1e-3)."""
    torch.manual_seed(seed)
    model = KoopmanModel(35, 12, latent)
    loss_module = KoopmanKStepLoss(model)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=1e-3)
    buffer = ds.replay_buffer(horizon + 1, batch, generator=torch.Generator().manual_seed(1))

    def step() -> None:
        out = loss_module(buffer.sample())
        total = out["loss_linear"] + out["loss_recon"]
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()

    return model, step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--latent", type=int, default=384)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--steps", type=int, default=10, help="optimizer steps per chunk")
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ds = synthetic_dataset(tempfile.mkdtemp(), 400, 101)
    ours_model, ours_step = tkoop_training(ds, args.latent, args.batch, args.horizon)
    plain_model = KoopmanModel(35, 12, args.latent)
    plain_model.load_state_dict(ours_model.state_dict())
    plain_opt = torch.optim.Adam(plain_model.parameters(), lr=1e-3)
    # the plain side: every window of H + 1 steps cut once, sampled by random index
    x_all, u_all = ds.rows["state"].reshape(400, 101, 35), ds.rows["action"].reshape(400, 101, 12)
    window = args.horizon + 1
    windows_x = x_all.unfold(1, window, 1).permute(0, 1, 3, 2).reshape(-1, window, 35)
    windows_u = u_all.unfold(1, window, 1).permute(0, 1, 3, 2).reshape(-1, window, 12)
    generator = torch.Generator().manual_seed(2)

    def ours_chunk() -> float:
        start = time.perf_counter()
        for _ in range(args.steps):
            ours_step()
        return args.steps * args.batch * args.horizon / (time.perf_counter() - start)

    def plain_chunk() -> float:
        start = time.perf_counter()
        for _ in range(args.steps):
            idx = torch.randint(0, windows_x.shape[0], (args.batch,), generator=generator)
            total = plain_loss(plain_model, windows_x[idx], windows_u[idx])
            plain_opt.zero_grad(set_to_none=True)
            total.backward()
            plain_opt.step()
        return args.steps * args.batch * args.horizon / (time.perf_counter() - start)

    ours_chunk(), plain_chunk()  # warm-up
    ours, plain = [], []
    for _ in range(args.repeats):
        ours.append(ours_chunk())
        plain.append(plain_chunk())
    print(json.dumps({
        "benchmark": "koopman_train", "latent_dim": args.latent, "batch_slices": args.batch,
        "horizon": args.horizon, "threads": args.threads, "repeats": args.repeats,
        "tkoop_transitions_per_s": float(np.median(ours)),
        "plain_transitions_per_s": float(np.median(plain)),
        "ratio": float(np.median(ours) / np.median(plain))}))


if __name__ == "__main__":
    main()
