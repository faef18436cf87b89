"""The MPC as a TorchRL-ready policy: reads ``"state"`` and ``"reference"``, writes ``"action"``.

``reference`` (N, H, n') holds x*_{t+1..t+H} in physical units; the policy normalises it
with the model's statistics, encodes z_t = g(x_t), solves Eq. 5 and applies u_t (receding
horizon), warm-starting the next solve from the shifted solution. Per method:

- Koopman / DKUC: one :class:`LinearMPC` (factorised once);
- DKAC: the MPC solves for the virtual input v = g_u(x_t) ⊙ u, with the box mapped through
  g_u(x_t) per robot, and u = v / g_u(x_t) (Shi and Meng's decoding, held over the horizon);
- DKRL: one :class:`LinearMPC` per cluster operator; each robot uses its state's cluster.

Per-robot boxes: ``forward(state, reference, u_min, u_max)`` with (N, m) bounds (e.g. the
range of each reference's own actions, as the authors clamp) intersected with the policy's
joint-range box. Action smoothing (``S > 0``, not in the paper): u_{-1} is the action this
policy applied last, or the measured joint positions (the first m state entries, the
neutral PD target) on the first step after :meth:`reset`.

Unconverged QP solves (rows that miss the KKT test, see :mod:`tkoop.control.box_qp`) are
counted in :attr:`qp_solves` / :attr:`qp_unconverged`. ``on_unconverged="fallback"``
(default) applies them anyway: the solver's answer is then its best feasible point, always
inside the box; ``"raise"`` raises :class:`~tkoop.errors.TkoopSolverError` instead.

Wrap it as ``TensorDictModule(policy, in_keys=["state", "reference"], out_keys=["action"])``
(:func:`as_policy_module`) to use it as a Collector policy.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from tkoop.control.mpc import LinearMPC, module_device
from tkoop.errors import TkoopConfigError, TkoopDataError, TkoopSolverError
from tkoop.models import ControlAffineKoopmanModel, KoopmanModel, LocalKoopmanModel


class KoopmanMPCPolicy(nn.Module):
    in_keys = ["state", "reference"]
    out_keys = ["action"]

    def __init__(self, model: KoopmanModel, horizon: int, u_min: torch.Tensor,
                 u_max: torch.Tensor, *, Q=1.0, R=1e-3, F=None, S=0.0, warm_start: bool = True,
                 regularization: float = 0.0, on_unconverged: str = "fallback",
                 solver_options: dict | None = None) -> None:
        super().__init__()
        if on_unconverged not in ("fallback", "raise"):
            raise TkoopConfigError(f"on_unconverged must be 'fallback' or 'raise', got "
                                   f"{on_unconverged!r}")
        self.model = model.eval()
        self.horizon, self.warm_start, self.on_unconverged = horizon, warm_start, on_unconverged
        # the MPC runs on the model's device; states arrive and actions leave on the env's
        self.device = module_device(model)
        self.u_min = torch.as_tensor(u_min, dtype=torch.float64, device=self.device)
        self.u_max = torch.as_tensor(u_max, dtype=torch.float64, device=self.device)
        F = Q if F is None else F
        n = model.state_dim
        options = dict(solver_options or {})  # tkoop.control.BoxQP's, e.g. scaling="jacobi"
        if isinstance(model, LocalKoopmanModel):
            A_k, B_k = model.operators()
            self.mpcs = [LinearMPC(A_k[c].detach().double(), B_k[c].detach().double(), n,
                                   horizon, Q, R, F, self.u_min, self.u_max,
                                   S=S, regularization=regularization, **options)
                         for c in range(model.num_clusters)]
        else:
            A, B = model.operators()
            self.mpcs = [LinearMPC(A.detach().double(), B.detach().double(), n, horizon, Q, R,
                                   F, self.u_min, self.u_max, S=S,
                                   regularization=regularization, **options)]
        self.smoothing = self.mpcs[0].condensed.smoothing
        self._warm: torch.Tensor | None = None
        self._last_action: torch.Tensor | None = None

    def reset(self) -> None:
        """Forgets the warm start and the last action (new episode)."""
        self._warm = None
        self._last_action = None

    @property
    def qp_solves(self) -> int:
        return sum(mpc.solves for mpc in self.mpcs)

    @property
    def qp_unconverged(self) -> int:
        return sum(mpc.unconverged for mpc in self.mpcs)

    def qp_counts(self) -> tuple[int, int]:
        """(QP solves, unconverged ones) so far."""
        return self.qp_solves, self.qp_unconverged

    def _bounds(self, n: int, u_min: torch.Tensor | None, u_max: torch.Tensor | None
                ) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, None]:
        """Per-robot boxes (N, m) intersected with the joint-range box, or (None, None)."""
        if u_min is None and u_max is None:
            return None, None
        lo = self.u_min.expand(n, -1) if u_min is None else torch.maximum(
            u_min.double(), self.u_min)
        hi = self.u_max.expand(n, -1) if u_max is None else torch.minimum(
            u_max.double(), self.u_max)
        if lo.shape != (n, self.u_min.shape[0]) or hi.shape != lo.shape:
            raise TkoopDataError(f"per-robot bounds must be ({n}, {self.u_min.shape[0]}), got "
                                 f"{tuple(lo.shape)} and {tuple(hi.shape)}")
        return lo, torch.maximum(hi, lo)  # an empty intersection collapses to the lower end

    @torch.no_grad()
    def forward(self, state: torch.Tensor, reference: torch.Tensor,
                u_min: torch.Tensor | None = None, u_max: torch.Tensor | None = None
                ) -> torch.Tensor:
        if reference.ndim != 3 or reference.shape[1] < self.horizon:
            raise TkoopDataError(f"reference must be (N, >= {self.horizon}, n'), got "
                                 f"{tuple(reference.shape)}")
        if not torch.isfinite(state).all():
            raise TkoopDataError("the state holds NaN or inf: no action from a broken state")
        out_device, dev = state.device, self.device
        state, reference = state.to(dev), reference.to(dev)
        u_min = None if u_min is None else u_min.to(dev)
        u_max = None if u_max is None else u_max.to(dev)
        m = self.model
        x_bar = m.normalizer.normalize(state)
        z0 = m.encode_normalized(x_bar).double()
        ref = m.normalizer.normalize(reference[:, :self.horizon]).double()
        warm = self._warm if (self.warm_start and self._warm is not None
                              and self._warm.shape[0] == state.shape[0]) else None
        n = state.shape[0]
        lo, hi = self._bounds(n, u_min, u_max)
        u_prev = None
        if self.smoothing:
            last = self._last_action
            u_prev = (last if last is not None and last.shape[0] == n
                      else state[:, :m.action_dim]).double()
        U = torch.empty(n, self.horizon, m.action_dim, dtype=torch.float64, device=dev)
        unconverged = torch.zeros(n, dtype=torch.bool, device=dev)
        if isinstance(m, LocalKoopmanModel):
            clusters = m.cluster(x_bar)
            for c in torch.unique(clusters).tolist():
                rows = clusters == c
                pick = (lambda t, rows=rows: None if t is None else t[rows])
                U[rows] = self.mpcs[c].solve(z0[rows], ref[rows], pick(warm), pick(lo),
                                             pick(hi), pick(u_prev))
                unconverged[rows] = self.mpcs[c].last_unconverged
        elif isinstance(m, ControlAffineKoopmanModel):
            gain = m.control_gain(x_bar).double()
            gain = torch.where(gain.abs() < 1e-6, torch.full_like(gain, 1e-6), gain)
            box_lo = self.u_min if lo is None else lo
            box_hi = self.u_max if hi is None else hi
            v_lo = torch.minimum(gain * box_lo, gain * box_hi)
            v_hi = torch.maximum(gain * box_lo, gain * box_hi)
            V = self.mpcs[0].solve(z0, ref, None if warm is None else warm * gain[:, None],
                                   u_min=v_lo, u_max=v_hi,
                                   u_prev=None if u_prev is None else u_prev * gain)
            U = V / gain[:, None]
            unconverged = self.mpcs[0].last_unconverged
        else:
            U = self.mpcs[0].solve(z0, ref, warm, lo, hi, u_prev)
            unconverged = self.mpcs[0].last_unconverged
        if self.on_unconverged == "raise" and bool(unconverged.any()):
            raise TkoopSolverError(
                f"{int(unconverged.sum())} of {n} MPC QPs missed the KKT test; raise the "
                f"solver's max_iter or use on_unconverged='fallback'")
        U = torch.maximum(torch.minimum(U, self.u_max), self.u_min)
        if lo is not None:
            U = torch.maximum(torch.minimum(U, hi[:, None]), lo[:, None])
        self._warm = LinearMPC.shift(U)
        self._last_action = U[:, 0].clone()
        return U[:, 0].to(out_device, state.dtype)


def as_policy_module(policy: KoopmanMPCPolicy) -> TensorDictModule:
    return TensorDictModule(policy, in_keys=list(policy.in_keys), out_keys=list(policy.out_keys))
