"""Learn the MPC cost of your own linear system from demonstrations (tkoop.control.learning).

    python examples/learn_mpc_cost.py              # two masses on springs, 300 Adam steps
    python examples/learn_mpc_cost.py --steps 100

A system x+ = A x + B u (two carts coupled by springs: positions and velocities, two force
inputs, dt = 0.05 s) is run by an "expert" MPC whose weights you do not know (Q = diag(10,
1, 1, 0.1) on the state, R = 0.01 on the inputs). Its first actions along its own closed
loop, tracking sine references from random starts, are the demonstrations. Starting from
Q = I, R = 1e-3, the cost is fit so that tkoop's MPC reproduces those actions: the gradient
of the imitation loss flows through the box QP's implicit differentiation. Only ratios of
the weights are identifiable (scaling Q and R together leaves the argmin unchanged), so the
weights are printed relative to the geometric mean of Q.

The model is any module with ``normalizer``, ``encode_normalized`` and ``operators()``; a
Koopman model from tkoop.models fits the same slot (that is what the reproduction does).
"""

from __future__ import annotations

import argparse

import torch
from torch import nn

from tkoop.control import LinearMPC
from tkoop.control.learning import (
    Demonstrations,
    ImitationConfig,
    LearnedMPCCost,
    MPCImitationLoss,
    fit_through_mpc,
)
from tkoop.models.koopman import StateNormalizer

DT, HORIZON = 0.05, 10
TRUE_Q = torch.tensor([10.0, 1.0, 1.0, 0.1], dtype=torch.float64)
TRUE_R = 0.01


class LinearSystem(nn.Module):
    """x+ = A x + B u in the slot of a Koopman model: no lifting (z = x), unit statistics."""

    def __init__(self, A: torch.Tensor, B: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("A", A)
        self.register_buffer("B", B)
        self.state_dim, self.action_dim = A.shape[0], B.shape[1]
        self.normalizer = StateNormalizer(torch.zeros(self.state_dim),
                                          torch.ones(self.state_dim))

    def encode_normalized(self, x_bar: torch.Tensor) -> torch.Tensor:
        return x_bar

    def operators(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.A, self.B


def two_carts() -> tuple[torch.Tensor, torch.Tensor]:
    """Carts of 1 kg, springs 4 N/m (wall-cart-cart), damping 0.2 N s/m, Euler at DT."""
    k, c = 4.0, 0.2
    stiffness = torch.tensor([[-2 * k, k], [k, -k]], dtype=torch.float64)
    continuous = torch.zeros(4, 4, dtype=torch.float64)
    continuous[:2, 2:] = torch.eye(2)
    continuous[2:, :2] = stiffness
    continuous[2:, 2:] = -c * torch.eye(2)
    A = torch.eye(4, dtype=torch.float64) + DT * continuous
    B = torch.zeros(4, 2, dtype=torch.float64)
    B[2:] = DT * torch.eye(2)
    return A, B


def expert_demonstrations(A, B, runs: int, steps: int, u_max: float) -> Demonstrations:
    """The expert's closed loop from random starts, tracking sine references."""
    g = torch.Generator().manual_seed(0)
    expert = LinearMPC(A, B, 4, HORIZON, TRUE_Q, TRUE_R, TRUE_Q,
                       -u_max * torch.ones(2, dtype=torch.float64),
                       u_max * torch.ones(2, dtype=torch.float64))
    t = torch.arange(steps + HORIZON + 1, dtype=torch.float64) * DT
    phase = 2 * torch.pi * torch.rand(runs, 1, generator=g, dtype=torch.float64)
    freq = 0.5 + torch.rand(runs, 1, generator=g, dtype=torch.float64)
    pos = torch.stack([torch.sin(freq * t + phase), 0.5 * torch.cos(freq * t + phase)], -1)
    vel = torch.stack([freq * torch.cos(freq * t + phase),
                       -0.5 * freq * torch.sin(freq * t + phase)], -1)
    ref = torch.cat([pos, vel], -1)  # (runs, T, 4)
    x = torch.randn(runs, 4, generator=g, dtype=torch.float64)
    u_prev = torch.zeros(runs, 2, dtype=torch.float64)
    rows = {k: [] for k in ("state", "reference", "action", "action_prev")}
    for i in range(steps):
        window = ref[:, i + 1:i + 1 + HORIZON]
        u = expert.solve(x, window)[:, 0]
        for key, value in zip(rows, (x, window, u, u_prev)):
            rows[key].append(value)
        x, u_prev = x @ A.T + u @ B.T, u
    cat = {k: torch.cat(v) for k, v in rows.items()}
    box = u_max * torch.ones_like(cat["action"])
    return Demonstrations(**cat, action_low=-box, action_high=box)


def relative(cost: LearnedMPCCost) -> tuple[torch.Tensor, float]:
    w = cost.weights()
    scale = w["Q"].log().mean().exp()
    return w["Q"] / scale, float(w["R"].mean() / scale)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    torch.manual_seed(0)
    A, B = two_carts()
    u_max = 3.0
    demos = expert_demonstrations(A, B, runs=32, steps=40, u_max=u_max)
    model = LinearSystem(A, B)
    cost = LearnedMPCCost(4, 2, Q=1.0, R=1e-3, S=0.0)  # S = 0: no smoothing term, as the expert
    loss = MPCImitationLoss(model, cost, HORIZON, action_scale=demos.action.std(0),
                            u_min=-u_max * torch.ones(2), u_max=u_max * torch.ones(2))
    history = fit_through_mpc(loss, demos, ImitationConfig(steps=args.steps, batch_size=256,
                                                           lr_cost=0.05), progress=False)
    q, r = relative(cost)
    true_scale = TRUE_Q.log().mean().exp()
    q_true, r_true = TRUE_Q / true_scale, TRUE_R / float(true_scale)
    print(f"{len(demos)} demonstration steps, {args.steps} Adam steps")
    print(f"first-action error: {history[0]['action_error']:.4f} -> "
          f"{history[-1]['action_error']:.4f}")
    print("Q / geomean(Q): learned " + ", ".join(f"{v:.3f}" for v in q.tolist())
          + " | true " + ", ".join(f"{v:.3f}" for v in q_true.tolist()))
    print(f"R / geomean(Q): learned {r:.5f} | true {r_true:.5f}")
    worst = max(float(((q - q_true) / q_true).abs().max()), abs(r - r_true) / r_true)
    print(f"largest relative weight error: {worst:.4f}")


if __name__ == "__main__":
    main()
