"""Learning through the MPC: cost weights, and the model, fit so the MPC imitates demos.

The references R and D(0) were produced by the walking policy, so a reference's recorded
action u*_i at its state x*_i is a demonstration. With the MPC's first action
u_0(x, x*_{1..H}; Q, R, S, A, B, g) (Eq. 5 on the model's normalised states, plus the
smoothing term with u_{-1} = u*_{i-1}), the imitation loss over demonstration steps i is

.. math::

    L_{imit} = \\frac{1}{N m} \\sum_i \\Big\\| \\frac{u_0(x^*_i, x^*_{i+1..i+H}) - u^*_i}
    {\\sigma_u} \\Big\\|_2^2

(sigma_u: the demonstrations' action spread per joint). Its gradient flows through the box
QP's implicit differentiation (:mod:`tkoop.control.diff`) and the condensation (plain
torch) into

- the cost, :class:`LearnedMPCCost`: Q = diag(exp(theta_q)) over the n' normalised state
  dimensions (F = Q, the paper's terminal weight), R = exp(theta_r) I_m and
  S = exp(theta_s) I_m, positive by construction;
- the model (control-aware fine-tuning): A, B and optionally the encoder g.

The argmin of Eq. 5 is unchanged when Q, R and S are scaled together, so only their ratios
are identifiable; :class:`LearnedMPCCost` keeps the mean of theta_q at its start value
(``fix_scale``) so the problem has one solution.

The demonstrations are the references' own steps (:func:`demonstrations`), or, with DAgger
(Ross, Gordon and Bagnell 2011), those aggregated with the states that the MPC itself
visits while it tracks, labelled by the expert that made the references
(:class:`DemonstrationRecorder`): a cost that imitates the expert only at the expert's own
states need not be right near them, where the closed loop goes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

from tkoop.control.box_qp import check_scaling
from tkoop.control.mpc import LinearMPC
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.models import KoopmanModel


class LearnedMPCCost(nn.Module):
    """Positive diagonal weights of Eq. 5 and of the smoothing term, as parameters."""

    def __init__(self, state_dim: int, action_dim: int, *, Q: float = 1.0, R: float = 1e-3,
                 S: float = 1e-4, fix_scale: bool = True) -> None:
        super().__init__()
        if min(Q, R) <= 0 or S < 0:
            raise TkoopConfigError(f"the starting weights must be positive (log-parametrised;"
                                   f" S = 0: no smoothing term), got Q {Q}, R {R}, S {S}")
        self.log_q = nn.Parameter(torch.full((state_dim,), float(Q)).log().double())
        self.log_r = nn.Parameter(torch.tensor(float(R)).log().double())
        # S = 0 keeps Eq. 5 without the smoothing term (log S = -inf, not learned)
        self.log_s = nn.Parameter(torch.tensor(float(S)).log().double(),
                                  requires_grad=S > 0)
        self.fix_scale = fix_scale
        self.register_buffer("log_q_mean", self.log_q.detach().mean().clone())
        self.state_dim, self.action_dim = state_dim, action_dim

    def weights(self) -> dict[str, torch.Tensor]:
        """Q (n',), R (m,), S (m,) float64 diagonals; F = Q."""
        log_q = self.log_q
        if self.fix_scale:  # mean(log Q) pinned: only the ratios of the weights move
            log_q = log_q - log_q.mean() + self.log_q_mean
            shift = self.log_q.mean() - self.log_q_mean
            log_r, log_s = self.log_r - shift, self.log_s - shift
        else:
            log_r, log_s = self.log_r, self.log_s
        m = self.action_dim
        return {"Q": log_q.exp(), "R": log_r.exp().expand(m), "S": log_s.exp().expand(m)}

    def as_config(self) -> dict[str, list[float] | float]:
        """The learned weights as plain numbers (for a config or a JSON record)."""
        w = {k: v.detach() for k, v in self.weights().items()}
        return {"Q": w["Q"].tolist(), "R": float(w["R"][0]), "S": float(w["S"][0])}


@dataclass
class Demonstrations:
    """Demonstration steps from references [N, L] (physical units)."""

    state: torch.Tensor  # (K, n') x*_i
    reference: torch.Tensor  # (K, H, n') x*_{i+1..i+H}
    action: torch.Tensor  # (K, m) u*_i
    action_prev: torch.Tensor  # (K, m) u*_{i-1}
    action_low: torch.Tensor  # (K, m) the reference's own action range (the MPC box)
    action_high: torch.Tensor

    def __len__(self) -> int:
        return self.state.shape[0]

    def cat(self, other: Demonstrations) -> Demonstrations:
        """Both sets of steps (DAgger's aggregation)."""
        return Demonstrations(**{k: torch.cat([getattr(self, k), getattr(other, k).to(
            getattr(self, k).dtype)]) for k in _DEMO_KEYS})

    def batch(self, index: torch.Tensor) -> TensorDict:
        return TensorDict({k: getattr(self, k)[index] for k in _DEMO_KEYS},
                          batch_size=[len(index)])


_DEMO_KEYS = ("state", "reference", "action", "action_prev", "action_low", "action_high")


def demonstrations(refs: TensorDictBase, horizon: int, start: int = 1,
                   stop: int | None = None, stride: int = 1,
                   state_key: str = "state") -> Demonstrations:
    """Every ``stride``-th step i in [start, stop) of every reference in ``refs`` [N, L]
    (keys ``state``, ``action``) that has H states after it: (x*_i, x*_{i+1..i+H}, u*_i,
    u*_{i-1}), with the reference's own action range as its box."""
    x, u = refs[state_key], refs["action"]
    n, length = x.shape[:2]
    stop = length - horizon if stop is None else min(stop, length - horizon)
    if start < 1 or stop <= start:
        raise TkoopDataError(f"references of {length} steps give no demonstration step in "
                             f"[{start}, {stop}) with {horizon} steps after it")
    steps = torch.arange(start, stop, max(1, stride), device=x.device)
    window = steps[:, None] + torch.arange(1, horizon + 1, device=x.device)[None]  # (T, H)
    flat = lambda t: t.reshape(-1, *t.shape[2:])
    low = u.amin(1, keepdim=True).expand(n, len(steps), -1)
    high = u.amax(1, keepdim=True).expand(n, len(steps), -1)
    return Demonstrations(state=flat(x[:, steps]), reference=flat(x[:, window]),
                          action=flat(u[:, steps]), action_prev=flat(u[:, steps - 1]),
                          action_low=flat(low), action_high=flat(high))


class DemonstrationRecorder:
    """A tracking controller (for :func:`tkoop.tracking.track`) that applies ``controller``'s
    actions and records, at every step, DAgger's data: the state the closed loop visited,
    the reference window and action box the controller was given, its previous action (u_{-1}
    of the smoothing term; the joint positions at the first step, as
    :class:`~tkoop.control.policy.KoopmanMPCPolicy` starts) and ``expert``'s action at that
    state, the label. ``expert`` reads the same step TensorDict (e.g. the walking policy's
    ``observation``: :class:`tkoop.tracking.ppo_controller`)."""

    def __init__(self, controller, expert, action_dim: int) -> None:
        self.controller, self.expert, self.action_dim = controller, expert, action_dim
        self.reset()

    def reset(self) -> None:
        self.controller.reset()
        self._steps: list[dict[str, torch.Tensor]] = []
        self._prev: torch.Tensor | None = None

    def qp_counts(self) -> tuple[int, int] | None:
        return self.controller.qp_counts()

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        action = self.controller(td)
        state = td["state"]
        prev = state[:, :self.action_dim] if self._prev is None else self._prev
        unbounded = torch.full_like(action, float("inf"))  # the joint range: the loss's own
        self._steps.append({"state": state, "reference": td["reference"],
                            "action": self.expert(td), "action_prev": prev,
                            "action_low": td.get("action_low", -unbounded),
                            "action_high": td.get("action_high", unbounded)})
        self._prev = action
        return action

    def demonstrations(self, steps_valid: torch.Tensor, stride: int = 1) -> Demonstrations:
        """Every ``stride``-th recorded step k of robot i with k < ``steps_valid[i]`` (its
        T_sur: the steps before it failed; a fallen robot's states teach nothing)."""
        if not self._steps:
            raise TkoopDataError("nothing recorded: track with this controller first")
        stacked = {k: torch.stack([s[k] for s in self._steps], 1) for k in _DEMO_KEYS}
        n, length = stacked["state"].shape[:2]
        k = torch.arange(length)[None]
        keep = (k < torch.as_tensor(steps_valid).reshape(n, 1)) & (k % max(1, stride) == 0)
        if not keep.any():
            raise TkoopDataError("no recorded step before a failure: every robot failed at "
                                 "its first step")
        return Demonstrations(**{key: v[keep] for key, v in stacked.items()})


class MPCImitationLoss(LossModule):
    """L_imit of the module doc for a :class:`~tkoop.models.KoopmanModel` and a
    :class:`LearnedMPCCost`. Reads ``state``, ``reference``, ``action``, ``action_prev``,
    ``action_low``, ``action_high`` (physical units) and returns ``loss_imitation`` and the
    mean absolute first-action error ``action_error`` [rad]. The MPC is rebuilt on every
    call, so gradients reach the cost and, unless frozen, A, B and the encoder.
    ``qp_scaling``: the box-QP solver's (:class:`tkoop.control.BoxQP`), as the tracking MPC
    that is evaluated uses it (the same QP, solved on the Jacobi-scaled Hessian or not)."""

    def __init__(self, model: KoopmanModel, cost: LearnedMPCCost, horizon: int,
                 action_scale: torch.Tensor, u_min: torch.Tensor, u_max: torch.Tensor, *,
                 qp_scaling: str = "none") -> None:
        super().__init__()
        self.qp_scaling = check_scaling(qp_scaling, "qp_scaling")
        if cost.state_dim != model.state_dim or cost.action_dim != model.action_dim:
            raise TkoopConfigError(f"the cost is for ({cost.state_dim}, {cost.action_dim}), "
                                   f"the model for ({model.state_dim}, {model.action_dim})")
        self.model, self.cost, self.horizon = model, cost, horizon
        self.register_buffer("action_scale", torch.as_tensor(action_scale).double()
                             .clamp_min(1e-6))
        self.register_buffer("u_min", torch.as_tensor(u_min).double())
        self.register_buffer("u_max", torch.as_tensor(u_max).double())

    def first_actions(self, td: TensorDictBase) -> torch.Tensor:
        """u_0 (B, m) of the MPC at the batch's states, differentiable."""
        m = self.model
        x = td["state"]
        if not torch.isfinite(x).all():
            raise TkoopDataError("demonstration states hold NaN or inf")
        z0 = m.encode_normalized(m.normalizer.normalize(x)).double()
        ref = m.normalizer.normalize(td["reference"][:, :self.horizon]).double()
        A, B = m.operators()
        w = self.cost.weights()
        mpc = LinearMPC(A.double(), B.double(), m.state_dim, self.horizon, w["Q"], w["R"],
                        w["Q"], self.u_min, self.u_max, S=w["S"], scaling=self.qp_scaling)
        lo = torch.maximum(td["action_low"].double(), self.u_min)
        hi = torch.maximum(torch.minimum(td["action_high"].double(), self.u_max), lo)
        return mpc.solve(z0, ref, u_min=lo, u_max=hi, u_prev=td["action_prev"].double())[:, 0]

    def forward(self, td: TensorDictBase) -> TensorDict:
        u0 = self.first_actions(td)
        err = (u0 - td["action"].double()) / self.action_scale
        return TensorDict({"loss_imitation": err.pow(2).mean(),
                           "action_error": (u0 - td["action"].double()).abs().mean().detach()},
                          batch_size=[])

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass


@dataclass
class ImitationConfig:
    """What :func:`fit_through_mpc` learns, and how long."""

    learn_cost: bool = True  # Q, R, S of :class:`LearnedMPCCost`
    learn_model: bool = False  # A, B (control-aware fine-tuning)
    learn_encoder: bool = False  # and the lifting network g'
    kstep_weight: float = 1.0  # weight of Eq. 6 on D(j) slices while the model learns
    steps: int = 300  # gradient steps
    batch_size: int = 256  # demonstration steps per step
    lr_cost: float = 0.05
    lr_model: float = 1e-4
    seed: int = 0

    def validate(self) -> None:
        if not (self.learn_cost or self.learn_model):
            raise TkoopConfigError("nothing to learn: set learn_cost and/or learn_model")
        if self.learn_encoder and not self.learn_model:
            raise TkoopConfigError("learn_encoder needs learn_model")
        if self.steps < 1 or self.batch_size < 1 or self.kstep_weight < 0:
            raise TkoopConfigError("steps and batch_size must be >= 1, kstep_weight >= 0")


def fit_through_mpc(loss: MPCImitationLoss, demos: Demonstrations, cfg: ImitationConfig, *,
                    kstep_loss: LossModule | None = None, kstep_batches=None,
                    progress: bool = True) -> list[dict]:
    """Adam on L_imit (+ ``kstep_weight`` x the ``loss_*`` of ``kstep_loss`` on batches drawn
    by ``kstep_batches()`` while the model learns). Returns one history row per 10 steps."""
    from tqdm import tqdm

    cfg.validate()
    model, cost = loss.model, loss.cost
    for p in cost.parameters():
        p.requires_grad_(cfg.learn_cost and bool(torch.isfinite(p).all()))
    for name, p in model.named_parameters():
        p.requires_grad_(cfg.learn_model and (cfg.learn_encoder or name.split(".")[0] in
                                              ("A", "B")))
    groups = []
    if cfg.learn_cost:
        groups.append({"params": [p for p in cost.parameters() if p.requires_grad],
                       "lr": cfg.lr_cost})
    if cfg.learn_model:
        groups.append({"params": [p for p in model.parameters() if p.requires_grad],
                       "lr": cfg.lr_model})
    optimizer = torch.optim.Adam(groups)
    generator = torch.Generator().manual_seed(cfg.seed)
    history, bar = [], tqdm(range(cfg.steps), desc="mpc learning", disable=not progress)
    for step in bar:
        index = torch.randint(len(demos), (min(cfg.batch_size, len(demos)),),
                              generator=generator)
        out = loss(demos.batch(index))
        total = out["loss_imitation"]
        kstep = None
        if cfg.learn_model and kstep_loss is not None and cfg.kstep_weight > 0:
            k_out = kstep_loss(kstep_batches())
            kstep = sum(v for k, v in k_out.items() if k.startswith("loss_"))
            total = total + cfg.kstep_weight * kstep
        if not torch.isfinite(total):
            raise TkoopDataError(f"learning through the MPC diverged at step {step} (loss "
                                 f"{float(total)}); lower lr_cost / lr_model")
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        if step % 10 == 0 or step == cfg.steps - 1:
            row = {"step": step, "loss_imitation": float(out["loss_imitation"].detach()),
                   "action_error": float(out["action_error"]),
                   "loss_kstep": None if kstep is None else float(kstep.detach())}
            history.append(row)
            bar.set_postfix(imitation=f"{row['loss_imitation']:.4g}")
    for p in [*cost.parameters(), *model.parameters()]:
        p.requires_grad_(False)
    return history
