"""ReferenceWindow: a TorchRL transform that feeds each robot its reference window.

With references x*_{0..L-1} per robot (N, L, n'), the transform keeps a time index t per
robot (reset to ``start_index``) and writes ``"reference"`` = x*_{t+1..t+H} (clamped at the
end) next to ``"state"`` at reset and after every step. This is what lets an MPC policy
(:class:`tkoop.control.policy.KoopmanMPCPolicy`) run as the policy of a TorchRL
``Collector`` over ``TransformedEnv(LeggedEnv(...), ReferenceWindow(...))``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs.transforms import Transform

from tkoop.errors import TkoopDataError


class ReferenceWindow(Transform):
    def __init__(self, references: torch.Tensor, horizon: int, start_index: int = 0) -> None:
        super().__init__(in_keys=[], out_keys=["reference"])
        if references.ndim != 3:
            raise TkoopDataError(f"references must be (N, L, n'), got {tuple(references.shape)}")
        self.register_buffer("references", references.float())
        self.horizon, self.start_index = horizon, start_index
        self.register_buffer("t", torch.full((references.shape[0],), start_index,
                                             dtype=torch.long))

    def _window(self) -> torch.Tensor:
        index = (self.t[:, None] + 1 + torch.arange(self.horizon)).clamp(
            max=self.references.shape[1] - 1)
        return torch.take_along_dim(self.references, index[..., None], dim=1)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if mask is None:
            self.t.fill_(self.start_index)
        else:
            self.t[mask.reshape(-1)] = self.start_index
        tensordict_reset.set("reference", self._window())
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        self.t += 1
        next_tensordict.set("reference", self._window())
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        n, _, dim = self.references.shape
        observation_spec["reference"] = Unbounded((n, self.horizon, dim),
                                                  device=observation_spec.device)
        return observation_spec
