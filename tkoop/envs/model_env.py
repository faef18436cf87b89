"""A learned world model as a TorchRL env, so that TorchRL's sampling planners (CEMPlanner,
MPPIPlanner) can roll it out to track a reference window.

State: ``"state"`` x (n', physical units), ``"reference"`` x*_{t+1..t+H} (H, n') and
``"ref_step"`` k (1,). Each step predicts x_{k+1} with the model and pays the tracking
cost in normalised coordinates, reward = -(x_bar_{k+1} - x_bar*_{k+1})^T diag(q) (...).
Specs are unbatched (``batch_size=None``), as TorchRL's planners need an env that is not
batch-locked; TorchRL 0.15's ``WorldModelEnv`` breaks on actions of more than one
dimension (docs/references.md, "TorchRL"), hence this ``ModelBasedEnvBase`` subclass.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase


class _TrackingTransition(nn.Module):
    def __init__(self, model: nn.Module, weights: torch.Tensor) -> None:
        super().__init__()
        self.model = model
        self.register_buffer("weights", weights)

    def forward(self, state: torch.Tensor, action: torch.Tensor, reference: torch.Tensor,
                ref_step: torch.Tensor) -> tuple[torch.Tensor, ...]:
        lead = state.shape[:-1]  # any leading dims (none for a single step, candidates in CEM)
        next_state = self.model(state.reshape(-1, state.shape[-1]),
                                action.reshape(-1, action.shape[-1])).reshape(state.shape)
        ref_step = ref_step.reshape(*lead, 1)
        index = ref_step.clamp(0, reference.shape[-2] - 1)
        target = torch.take_along_dim(reference, index.unsqueeze(-1).expand(
            *index.shape[:-1], 1, reference.shape[-1]), dim=-2).squeeze(-2)
        norm = self.model.normalizer
        err = norm.normalize(next_state) - norm.normalize(target)
        reward = -(self.weights * err.square()).sum(-1, keepdim=True)
        done = torch.zeros_like(reward, dtype=torch.bool)
        return next_state, ref_step + 1, reward, done, done.clone()


class WorldModelTrackingEnv(ModelBasedEnvBase):
    """See the module doc. ``weights``: diag(Q) on the normalised state (default ones)."""

    def __init__(self, model: nn.Module, horizon: int, u_min: torch.Tensor, u_max: torch.Tensor,
                 weights: torch.Tensor | None = None, device: str | torch.device = "cpu") -> None:
        n = model.state_dim
        weights = torch.ones(n) if weights is None else torch.as_tensor(weights,
                                                                        dtype=torch.float32)
        transition = TensorDictModule(
            _TrackingTransition(model, weights),
            in_keys=["state", "action", "reference", "ref_step"],
            out_keys=["state", "ref_step", "reward", "done", "terminated"])
        super().__init__(transition, device=device, batch_size=None)
        self.horizon = horizon
        self.observation_spec = Composite(
            state=Unbounded((n,)), reference=Unbounded((horizon, n)),
            ref_step=Unbounded((1,), dtype=torch.long))
        self.state_spec = self.observation_spec.clone()
        self.action_spec = Bounded(low=torch.as_tensor(u_min, dtype=torch.float32),
                                   high=torch.as_tensor(u_max, dtype=torch.float32),
                                   shape=(model.action_dim,))
        self.reward_spec = Unbounded((1,))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """Keeps the given ``"state"`` and ``"reference"``; the reference step restarts at 0."""
        if tensordict is None:
            return self.observation_spec.zero()
        out = tensordict.select("state", "reference").clone()
        out.set("ref_step", torch.zeros(*out.batch_size, 1, dtype=torch.long))
        return out
