"""A Koopman model (Eq. 3-4) trained with the k-step loss (Eq. 6) on your own trajectories.

    python examples/koopman_on_own_data.py --steps 300

Any system works: give a TensorDict [num_trajectories, T] with ``"state"`` x_t and
``"action"`` u_t. Here a damped pendulum simulated in a few lines; the model is
z = [x_bar, g'(x_bar)], z+ = A z + B u, trained on random-replay slices of H + 1 steps and
scored with the paper's E_pre(k) on held-out trajectories.
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict

from tkoop.data import slice_replay_buffer
from tkoop.metrics import kstep_prediction_error
from tkoop.models import KoopmanModel
from tkoop.objectives import KoopmanKStepLoss

DT = 0.05  # [s]


def pendulum_step(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """theta'' = -(g / l) sin(theta) - c theta' + u, semi-implicit Euler (g/l = 9.81, c = 0.1)."""
    theta, omega = x[..., 0], x[..., 1]
    omega = omega + DT * (-9.81 * torch.sin(theta) - 0.1 * omega + u[..., 0])
    return torch.stack([theta + DT * omega, omega], -1)


def simulate_pendulum(num: int, steps: int, seed: int = 0) -> TensorDict:
    """[num, steps + 1] trajectories under random torques in [-2, 2] N m/kg m^2."""
    g = torch.Generator().manual_seed(seed)
    x = torch.stack([torch.rand(num, generator=g) * 4 - 2, torch.randn(num, generator=g)], -1)
    states, actions = [], []
    for _ in range(steps + 1):
        u = torch.rand(num, 1, generator=g) * 4 - 2
        states.append(x)
        actions.append(u)
        x = pendulum_step(x, u)
    return TensorDict(state=torch.stack(states, 1), action=torch.stack(actions, 1),
                      batch_size=[num, steps + 1])


def train_koopman(data: TensorDict, latent_dim: int = 16, horizon: int = 10, steps: int = 500,
                  seed: int = 0) -> KoopmanModel:
    torch.manual_seed(seed)
    num, length = data.batch_size
    rows = data.clone()
    rows.set("traj_id", torch.arange(num)[:, None].expand(num, length).clone())
    rows = rows.reshape(-1)
    x = rows["state"]
    model = KoopmanModel(2, 1, latent_dim, state_mean=x.mean(0), state_std=x.std(0),
                         hidden=64, blocks=2)
    loss = KoopmanKStepLoss(model, gamma=0.99, alpha=0.1)
    buffer = slice_replay_buffer(rows, horizon + 1, 64,
                                 generator=torch.Generator().manual_seed(seed))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(steps):
        out = loss(buffer.sample())
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
    return model.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="Adam steps")
    args = parser.parse_args()
    train, held_out = simulate_pendulum(256, 60, seed=0), simulate_pendulum(32, 60, seed=1)
    model = train_koopman(train, steps=args.steps)
    untrained = train_koopman(train, steps=0)
    ks = (1, 5, 10)
    trajs = list(held_out.unbind(0))
    before = kstep_prediction_error(untrained, trajs, ks=ks, normalizer=model.normalizer)
    after = kstep_prediction_error(model, trajs, ks=ks)
    print("E_pre(k) untrained:", {k: round(v, 4) for k, v in before.items()})
    print("E_pre(k) trained:  ", {k: round(v, 4) for k, v in after.items()})


if __name__ == "__main__":
    main()
