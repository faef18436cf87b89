"""TorchRL's CEM planner over a learned model wrapped as WorldModelTrackingEnv."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.modules import CEMPlanner

from tkoop.envs.model_env import WorldModelTrackingEnv
from tkoop.models import KoopmanModel


def _linear_model() -> KoopmanModel:
    """x+ = 0.9 x + G u exactly (g' = 0)."""
    torch.manual_seed(0)
    model = KoopmanModel(2, 1, 4, hidden=8, blocks=1)
    with torch.no_grad():
        model.lift_net.final.weight.zero_()
        model.lift_net.final.bias.zero_()
        model.A.weight.zero_()
        model.A.weight[:2, :2] = 0.9 * torch.eye(2)
        model.B.weight.zero_()
        model.B.weight[:2, 0] = torch.tensor([1.0, 0.5])
    return model


def test_cem_plans_through_the_model_and_beats_doing_nothing() -> None:
    model = _linear_model()
    env = WorldModelTrackingEnv(model, horizon=4, u_min=torch.tensor([-1.0]),
                                u_max=torch.tensor([1.0]))
    # the reference is what u = 0.6 for 4 steps produces from x0 = 0
    x, ref = torch.zeros(2), []
    for _ in range(4):
        x = 0.9 * x + torch.tensor([1.0, 0.5]) * 0.6
        ref.append(x)
    td = TensorDict(state=torch.zeros(2), reference=torch.stack(ref),
                    ref_step=torch.zeros(1, dtype=torch.long), batch_size=[])
    torch.manual_seed(0)
    planner = CEMPlanner(env, planning_horizon=4, optim_steps=6, num_candidates=128, top_k=16)
    action = planner(td.clone())["action"]
    assert action.shape == (1,) and -1.0 <= float(action) <= 1.0
    assert abs(float(action) - 0.6) < 0.15

    @torch.no_grad()
    def cost(u: float) -> float:
        state, total = env.reset(td.clone()), 0.0
        for _ in range(4):
            out = env.step(state.set("action", torch.full((1,), u)))
            total -= float(out["next", "reward"])
            state = out["next"]
        return total

    assert cost(float(action)) < 0.2 * cost(0.0)
