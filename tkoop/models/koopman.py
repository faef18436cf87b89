"""Koopman world models with a linear latent transition.

All work on normalised states :math:`\\bar x = (x - \\mu) / \\sigma` (per-dimension statistics of
the training data, Section 4.1); actions stay in radians, as in the authors' code.

- :class:`KoopmanModel` (the incremental method, Eq. 3-4; also DKUC, whose structure is
  the same, Shi and Meng 2022):

  .. math::

      z = g(\\bar x) = [\\bar x, g'(\\bar x)] \\in \\mathbb R^n, \\qquad z^+ = A z + B u,
      \\qquad \\bar x = P z = z_{1:n'}

- :class:`ControlAffineKoopmanModel` (DKAC, Shi and Meng 2022):
  :math:`z^+ = A z + B (g_u(\\bar x) \\odot u)` with an auxiliary control network g_u fed
  with the (detached) predicted state.
- :class:`LocalKoopmanModel` (DKRL, Song et al. 2021): one :math:`(A_k, B_k)` per cluster
  of a Gaussian mixture over the normalised state space on a shared lift; a prediction
  from :math:`x_t` uses the operator of :math:`x_t`'s cluster for the whole horizon.

Shapes: x (B, n'), u (B, m) or (B, H, m), z (B, n); rollouts return (B, H, n).
"""

from __future__ import annotations

import torch
from torch import nn

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.models.encoder import ResidualNetwork
from tkoop.models.gmm import DiagonalGMM


def _orthogonal_init(weight: torch.Tensor, gain: float = 0.9) -> None:
    """Shi and Meng's (and the authors') A init: Gaussian(0, 1/N), then U V^T * 0.9."""
    with torch.no_grad():
        n = weight.shape[0]
        u, _, v = torch.linalg.svd(torch.randn_like(weight) / n)
        weight.copy_(u @ v * gain)


class StateNormalizer(nn.Module):
    """x_bar = (x - mean) / std, per dimension."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        if mean.shape != std.shape or mean.ndim != 1:
            raise TkoopConfigError("normaliser mean and std must be 1-D of the state size")
        if not (torch.isfinite(mean).all() and (std > 0).all()):
            raise TkoopDataError("normaliser statistics must be finite with std > 0")
        self.register_buffer("mean", mean.float().clone())
        self.register_buffer("std", std.float().clone())

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def denormalize(self, x_bar: torch.Tensor) -> torch.Tensor:
        return x_bar * self.std + self.mean


class KoopmanModel(nn.Module):
    """z = [x_bar, g'(x_bar)], z+ = A z + B u (Eq. 3-4). ``latent_dim`` is n (>= n' + 1).

    x_bar = (x - mean) / std is the normalised state (n'), g' a ResNet; the first n' latent
    coordinates are x_bar itself, so P z = z[:n'] decodes without a network.

    >>> import torch
    >>> model = KoopmanModel(state_dim=3, action_dim=2, latent_dim=8, hidden=16, blocks=1)
    >>> z = model.encode(torch.zeros(4, 3))
    >>> z.shape, bool((model.decode(z) == 0).all())
    (torch.Size([4, 8]), True)
    >>> model.predict_states(torch.zeros(4, 3), torch.zeros(4, 6, 2)).shape   # 6 steps
    torch.Size([4, 6, 3])
    """

    in_keys = ["state", "action"]
    out_keys = ["next_state_pred"]

    def __init__(self, state_dim: int, action_dim: int, latent_dim: int, *,
                 state_mean: torch.Tensor | None = None, state_std: torch.Tensor | None = None,
                 hidden: int = 256, blocks: int = 3) -> None:
        super().__init__()
        if latent_dim <= state_dim:
            raise TkoopConfigError(f"latent_dim n = {latent_dim} must exceed the state dim "
                                   f"n' = {state_dim} (z = [x, g'(x)])")
        self.state_dim, self.action_dim, self.latent_dim = state_dim, action_dim, latent_dim
        self.hidden, self.blocks = hidden, blocks
        mean = torch.zeros(state_dim) if state_mean is None else torch.as_tensor(state_mean)
        std = torch.ones(state_dim) if state_std is None else torch.as_tensor(state_std)
        self.normalizer = StateNormalizer(mean, std)
        self.lift_net = ResidualNetwork(state_dim, latent_dim - state_dim, hidden, blocks)
        self.A = nn.Linear(latent_dim, latent_dim, bias=False)
        self.B = nn.Linear(action_dim, latent_dim, bias=False)
        _orthogonal_init(self.A.weight)

    # ---- the maths ----------------------------------------------------------------------
    def encode_normalized(self, x_bar: torch.Tensor) -> torch.Tensor:
        """g(x_bar) = [x_bar, g'(x_bar)]."""
        return torch.cat([x_bar, self.lift_net(x_bar)], -1)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """z_t = g(x_t) from physical states."""
        return self.encode_normalized(self.normalizer.normalize(x))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """P z: the normalised state part of the latent."""
        return z[..., : self.state_dim]

    def step(self, z: torch.Tensor, u: torch.Tensor, x0_bar: torch.Tensor | None = None
             ) -> torch.Tensor:
        """z+ = A z + B u."""
        return self.A(z) + self.B(u)

    def rollout(self, z0: torch.Tensor, actions: torch.Tensor,
                x0_bar: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n), (B, H, m) -> predicted latents z_1..z_H, (B, H, n)."""
        z, out = z0, []
        for h in range(actions.shape[1]):
            z = self.step(z, actions[:, h], x0_bar)
            out.append(z)
        return torch.stack(out, 1)

    def predict_states(self, x0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Physical states x_1..x_H predicted from x_0 and u_0..u_{H-1}: (B, H, n')."""
        x0_bar = self.normalizer.normalize(x0)
        z = self.rollout(self.encode_normalized(x0_bar), actions, x0_bar)
        return self.normalizer.denormalize(self.decode(z))

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """One-step prediction of the next physical state (TensorDictModule entry point)."""
        return self.predict_states(state, action.unsqueeze(-2)).squeeze(-2)

    # ---- linear operators for the MPC -----------------------------------------------------
    def operators(self, x_bar: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(A (n, n), B (n, m)) of z+ = A z + B u."""
        return self.A.weight, self.B.weight

    # ---- continual lifting ------------------------------------------------------------------
    def config(self) -> dict:
        return {"state_dim": self.state_dim, "action_dim": self.action_dim,
                "latent_dim": self.latent_dim, "hidden": self.hidden, "blocks": self.blocks}

    def lift(self, delta_n: int, *, warm_start: bool = False) -> KoopmanModel:
        """The next iteration's model with latent dimension n + delta_n (Algorithm 1).

        Default: a fresh model (the authors retrain from scratch every iteration). With
        ``warm_start`` the encoder's hidden layers, the old rows of its output layer and the
        old blocks of A and B are copied; new rows start small (A new block 0.9 I-scaled
        orthogonal, B new rows 0), so the old latent dynamics are kept exactly at start.
        """
        if delta_n < 1:
            raise TkoopConfigError(f"delta_n must be >= 1, got {delta_n}")
        cfg = self.config() | {"latent_dim": self.latent_dim + delta_n}
        new = type(self)(**cfg, state_mean=self.normalizer.mean, state_std=self.normalizer.std,
                         **self._extra_init())
        if warm_start:
            n = self.latent_dim
            with torch.no_grad():
                own, other = self.lift_net.state_dict(), new.lift_net.state_dict()
                for key, value in own.items():
                    if key.startswith("final"):
                        other[key][: value.shape[0]] = value
                    else:
                        other[key] = value
                new.lift_net.load_state_dict(other)
                new.A.weight[:n, :n] = self.A.weight
                new.A.weight[:n, n:] = 0.0
                new.A.weight[n:, :n] = 0.0
                new.B.weight[:n] = self.B.weight
                new.B.weight[n:] = 0.0
                self._warm_start_extra(new)
        return new

    def _extra_init(self) -> dict:
        return {}

    def _warm_start_extra(self, new: KoopmanModel) -> None:
        pass


class ControlAffineKoopmanModel(KoopmanModel):
    """DKAC: z+ = A z + B (g_u(x_bar) ⊙ u), g_u a residual net of the (detached) state.

    Verified against Shi and Meng's ``Learn_KoopmanNonlinearA_with_KlinearEig.py``: the
    control term is ``bilinear_net(x) * u`` with x the predicted state, detached; our
    reading: b_dim = m (one gain per input) and the residual network of Table 5.
    """

    def __init__(self, state_dim: int, action_dim: int, latent_dim: int, **kwargs) -> None:
        super().__init__(state_dim, action_dim, latent_dim, **kwargs)
        self.control_net = ResidualNetwork(state_dim, action_dim, self.hidden, self.blocks)

    def control_gain(self, x_bar: torch.Tensor) -> torch.Tensor:
        """g_u(x_bar): (B, m)."""
        return self.control_net(x_bar)

    def step(self, z: torch.Tensor, u: torch.Tensor, x0_bar: torch.Tensor | None = None
             ) -> torch.Tensor:
        gain = self.control_gain(self.decode(z).detach())
        return self.A(z) + self.B(gain * u)

    def _warm_start_extra(self, new: KoopmanModel) -> None:
        new.control_net.load_state_dict(self.control_net.state_dict())


class LocalKoopmanModel(KoopmanModel):
    """DKRL: operators (A_k, B_k), k = 1..K, one per GMM cluster of x_bar (Table 5: K = 5).

    Unverified (no official code exists, see docs/references.md, "DKRL"): the clustering
    (diagonal GMM by EM on the normalised training states), hard assignment by the
    slice's first state, and end-to-end training of lift and operators with the k-step loss
    are our reading of "local Koopman operators".
    """

    def __init__(self, state_dim: int, action_dim: int, latent_dim: int, *,
                 num_clusters: int = 5, **kwargs) -> None:
        super().__init__(state_dim, action_dim, latent_dim, **kwargs)
        self.num_clusters = num_clusters
        self.gmm = DiagonalGMM(num_clusters, state_dim)
        # every (A_k, B_k) starts as T(0)'s (A, B) at init: A's orthogonal init and B's
        # nn.Linear init, U(+-1/sqrt(m)). (Before commit 1adedba, B_k was drawn by
        # kaiming_uniform_ on the (K, n, m) tensor: fan-in n*m, U(+-1/sqrt(n m)), 20x smaller.)
        self.A_k = nn.Parameter(torch.stack([self.A.weight.detach().clone()
                                             for _ in range(num_clusters)]))
        self.B_k = nn.Parameter(torch.stack([self.B.weight.detach().clone()
                                             for _ in range(num_clusters)]))
        del self.A, self.B

    def _extra_init(self) -> dict:
        return {"num_clusters": self.num_clusters}

    def cluster(self, x_bar: torch.Tensor) -> torch.Tensor:
        return self.gmm.assign(x_bar)

    def step(self, z: torch.Tensor, u: torch.Tensor, x0_bar: torch.Tensor | None = None
             ) -> torch.Tensor:
        if x0_bar is None:
            raise TkoopDataError("LocalKoopmanModel.step needs x0_bar to pick the operator")
        return self._step_clusters(z, u, self.cluster(x0_bar))

    def _step_clusters(self, z: torch.Tensor, u: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """z+ = A_k z + B_k u, one matrix product per cluster present in the batch."""
        out = torch.empty_like(z)
        for c in torch.unique(k).tolist():
            rows = k == c
            out[rows] = z[rows] @ self.A_k[c].T + u[rows] @ self.B_k[c].T
        return out

    def rollout(self, z0: torch.Tensor, actions: torch.Tensor,
                x0_bar: torch.Tensor | None = None) -> torch.Tensor:
        if x0_bar is None:
            raise TkoopDataError("LocalKoopmanModel.rollout needs x0_bar to pick the operator")
        k = self.cluster(x0_bar)  # the operator of x_t's cluster for the whole horizon
        z, out = z0, []
        for h in range(actions.shape[1]):
            z = self._step_clusters(z, actions[:, h], k)
            out.append(z)
        return torch.stack(out, 1)

    def operators(self, x_bar: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(A_k, B_k) of each state's cluster: (B, n, n), (B, n, m); all K without x_bar."""
        if x_bar is None:
            return self.A_k, self.B_k
        k = self.cluster(x_bar)
        return self.A_k[k], self.B_k[k]

    def lift(self, delta_n: int, *, warm_start: bool = False) -> LocalKoopmanModel:
        new = super().lift(delta_n, warm_start=False)
        new.gmm.load_state_dict(self.gmm.state_dict())
        if warm_start:
            raise TkoopConfigError("warm-start lifting is implemented for the global models only")
        return new
