"""The walking policy of the paper's initial data collector (Section 3.1): a Gaussian MLP
actor whose mean is a joint target around the standing pose, and an MLP critic.

.. math::

    u = q_0 + s \\, a, \\qquad a \\sim \\mathcal N(\\mu_\\theta(\\bar o), \\sigma^2),
    \\qquad \\bar o = \\mathrm{clip}((o - m) / \\sqrt{v + 10^{-8}}, -5, 5)

with ``s`` the action scale (0.25 rad for the quadrupeds, as in IsaacLab's Go2/A1 configs),
``m, v`` running statistics of the observation (frozen during each PPO update and updated
after it), and a state-independent log standard deviation. The distribution is written
in joint-target space (``loc = q0 + s mu``, ``scale = s sigma``); PPO's probability ratio
and the Gaussian KL are invariant to this affine map.

Legs-only humanoid policies (unitree_rl_gym's H1 / G1): with ``controlled`` joints the MLP
outputs those joints' targets only; every other joint is held by the PD at q0 (loc = q0,
scale = ``HELD_SCALE``, fixed buffers). The action is still the full joint-target vector
that is applied, which is what the datasets record. The held joints' terms of the log
probability do not depend on the parameters, so they cancel in PPO's ratio and add nothing
to the KL; their exploration noise is 1e-6 rad.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from tkoop.errors import TkoopConfigError


class RunningNorm(nn.Module):
    """Per-dimension running mean / variance of the observation (Chan et al. merge)."""

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.clip, self.eps = clip, eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(self.mean)
        n, batch_mean, batch_var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * (n / total).float()
        m2 = self.var * self.count.float() + batch_var * n + delta.square() * (
            self.count * n / total).float()
        self.var.copy_(m2 / total.float())
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


HELD_SCALE = 1e-6  # [rad] the fixed spread of a joint the policy does not control


class JointTargetGaussian(nn.Module):
    """obs -> (loc, scale) of joint targets: loc = q0 + s mu(norm(obs)), scale = s exp(log_std)
    on the ``controlled`` joints (all by default); q0 and ``HELD_SCALE`` on the others."""

    def __init__(self, obs_norm: RunningNorm, body: nn.Module, default_pose: torch.Tensor,
                 action_scale: float, init_std: float,
                 controlled: Sequence[int] | None = None) -> None:
        super().__init__()
        self.obs_norm, self.body = obs_norm, body
        self.register_buffer("default_pose", default_pose.float().clone())
        index = torch.arange(len(default_pose)) if controlled is None else \
            torch.as_tensor(list(controlled), dtype=torch.long)
        self.register_buffer("controlled", index, persistent=False)  # from the config
        self.action_scale = action_scale
        self.log_std = nn.Parameter(torch.full((len(index),), float(init_std)).log())

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu = self.body(self.obs_norm(observation))
        lead = mu.shape[:-1]
        loc = self.default_pose.expand(*lead, -1).clone()
        loc[..., self.controlled] = self.default_pose[self.controlled] + self.action_scale * mu
        scale = torch.full_like(loc, HELD_SCALE)
        scale[..., self.controlled] = (self.action_scale * self.log_std.exp()).expand_as(mu)
        return loc, scale


def make_walking_actor_critic(obs_dim: int, default_pose: Sequence[float], *,
                              action_scale: float = 0.25, hidden: Sequence[int] = (128, 128, 128),
                              init_std: float = 1.0, device: str | torch.device = "cpu",
                              controlled: Sequence[int] | None = None,
                              ) -> tuple[ProbabilisticActor, ValueOperator, RunningNorm]:
    """Actor (reads ``"observation"``, writes ``"loc"``, ``"scale"``, ``"action"``,
    ``"action_log_prob"``), critic (writes ``"state_value"``) and their shared
    observation normaliser. ELU MLPs as in IsaacLab's rsl_rl PPO configs. ``controlled``:
    the joints the actor drives (all by default; the others are held at q0)."""
    q0 = torch.as_tensor(default_pose, dtype=torch.float32)
    norm = RunningNorm(obs_dim)
    outputs = len(q0) if controlled is None else len(controlled)
    body = MLP(in_features=obs_dim, out_features=outputs, num_cells=list(hidden),
               activation_class=nn.ELU)
    head = JointTargetGaussian(norm, body, q0, action_scale, init_std, controlled)
    actor = ProbabilisticActor(
        TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], distribution_class=IndependentNormal, return_log_prob=True)
    critic_body = MLP(in_features=obs_dim, out_features=1, num_cells=list(hidden),
                      activation_class=nn.ELU)
    critic = ValueOperator(nn.Sequential(_Normalised(norm), critic_body),
                           in_keys=["observation"])
    return actor.to(device), critic.to(device), norm.to(device)


class _Normalised(nn.Module):
    """Applies a shared :class:`RunningNorm` without owning it (no duplicate parameters)."""

    def __init__(self, norm: RunningNorm) -> None:
        super().__init__()
        self._norm = [norm]  # a list hides it from this module's state_dict

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._norm[0](x)


def gaussian_kl(loc_old: torch.Tensor, scale_old: torch.Tensor, loc_new: torch.Tensor,
                scale_new: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of KL(N_old || N_new), summed over action dimensions.

    KL = sum_i log(s_new / s_old) + (s_old^2 + (mu_old - mu_new)^2) / (2 s_new^2) - 1/2
    """
    kl = (torch.log(scale_new / scale_old)
          + (scale_old.square() + (loc_old - loc_new).square()) / (2.0 * scale_new.square())
          - 0.5)
    return kl.sum(-1).mean()


def controlled_joints(joints: Sequence[str], patterns: Sequence[str] | None) -> list[int] | None:
    """Indices of the joints whose names contain one of ``patterns`` (None: all joints,
    returned as None), e.g. ``("hip", "knee", "ankle")`` for a humanoid's legs."""
    if patterns is None:
        return None
    index = [i for i, name in enumerate(joints) if any(p in name for p in patterns)]
    if not index:
        raise TkoopConfigError(f"no joint matches {list(patterns)}; the joints are "
                               f"{list(joints)}")
    return index
