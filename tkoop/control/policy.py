"""The MPC as a TorchRL-ready policy: reads ``"state"`` and ``"reference"``, writes ``"action"``.

``reference`` (N, H, n') holds x*_{t+1..t+H} in physical units; the policy normalises it
with the model's statistics, encodes z_t = g(x_t), solves Eq. 5 and applies u_t (receding
horizon), warm-starting the next solve from the shifted solution. Per method:

- Koopman / DKUC: one :class:`LinearMPC` (factorised once);
- DKAC: the MPC solves for the virtual input v = g_u(x_t) ⊙ u, with the box mapped through
  g_u(x_t) per robot, and u = v / g_u(x_t) (Shi and Meng's decoding, held over the horizon);
- DKRL: one :class:`LinearMPC` per cluster operator; each robot uses its state's cluster.

Wrap it as ``TensorDictModule(policy, in_keys=["state", "reference"], out_keys=["action"])``
(:func:`as_policy_module`) to use it as a Collector policy.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from tkoop.control.mpc import LinearMPC
from tkoop.errors import TkoopDataError
from tkoop.models import ControlAffineKoopmanModel, KoopmanModel, LocalKoopmanModel


class KoopmanMPCPolicy(nn.Module):
    in_keys = ["state", "reference"]
    out_keys = ["action"]

    def __init__(self, model: KoopmanModel, horizon: int, u_min: torch.Tensor,
                 u_max: torch.Tensor, *, Q=1.0, R=1e-3, F=None, warm_start: bool = True,
                 regularization: float = 0.0) -> None:
        super().__init__()
        self.model = model.eval()
        self.horizon, self.warm_start = horizon, warm_start
        self.u_min = torch.as_tensor(u_min, dtype=torch.float64)
        self.u_max = torch.as_tensor(u_max, dtype=torch.float64)
        F = Q if F is None else F
        n = model.state_dim
        if isinstance(model, LocalKoopmanModel):
            A_k, B_k = model.operators()
            self.mpcs = [LinearMPC(A_k[c].detach().double(), B_k[c].detach().double(), n,
                                   horizon, Q, R, F, self.u_min, self.u_max,
                                   regularization=regularization)
                         for c in range(model.num_clusters)]
        else:
            A, B = model.operators()
            self.mpcs = [LinearMPC(A.detach().double(), B.detach().double(), n, horizon, Q, R,
                                   F, self.u_min, self.u_max, regularization=regularization)]
        self._warm: torch.Tensor | None = None

    def reset(self) -> None:
        """Forgets the warm start (new episode)."""
        self._warm = None

    @torch.no_grad()
    def forward(self, state: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        if reference.ndim != 3 or reference.shape[1] < self.horizon:
            raise TkoopDataError(f"reference must be (N, >= {self.horizon}, n'), got "
                                 f"{tuple(reference.shape)}")
        if not torch.isfinite(state).all():
            raise TkoopDataError("the state holds NaN or inf: no action from a broken state")
        m = self.model
        x_bar = m.normalizer.normalize(state)
        z0 = m.encode_normalized(x_bar).double()
        ref = m.normalizer.normalize(reference[:, :self.horizon]).double()
        warm = self._warm if (self.warm_start and self._warm is not None
                              and self._warm.shape[0] == state.shape[0]) else None
        n = state.shape[0]
        U = torch.empty(n, self.horizon, m.action_dim, dtype=torch.float64)
        if isinstance(m, LocalKoopmanModel):
            clusters = m.cluster(x_bar)
            for c in torch.unique(clusters).tolist():
                rows = clusters == c
                U[rows] = self.mpcs[c].solve(z0[rows], ref[rows],
                                             None if warm is None else warm[rows])
        elif isinstance(m, ControlAffineKoopmanModel):
            gain = m.control_gain(x_bar).double()
            gain = torch.where(gain.abs() < 1e-6, torch.full_like(gain, 1e-6), gain)
            v_lo = torch.minimum(gain * self.u_min, gain * self.u_max)
            v_hi = torch.maximum(gain * self.u_min, gain * self.u_max)
            V = self.mpcs[0].solve(z0, ref, None if warm is None else warm * gain[:, None],
                                   u_min=v_lo, u_max=v_hi)
            U = V / gain[:, None]
        else:
            U = self.mpcs[0].solve(z0, ref, warm)
        U = torch.maximum(torch.minimum(U, self.u_max), self.u_min)
        self._warm = LinearMPC.shift(U)
        return U[:, 0].to(state.dtype)


def as_policy_module(policy: KoopmanMPCPolicy) -> TensorDictModule:
    return TensorDictModule(policy, in_keys=list(policy.in_keys), out_keys=list(policy.out_keys))
