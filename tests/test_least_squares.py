"""The least-squares refit of (A, B) on a learned lift: exact on data it can fit, optimal
(normal equations) on data it cannot, refused for models that do not step linearly."""

from __future__ import annotations

import pytest
import torch

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.models import ControlAffineKoopmanModel, KoopmanModel
from tkoop.models.least_squares import refit_linear_operators, ridge_regression


def _pendulum(n: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """A damped torque-driven pendulum, x = (angle, rate), dt 0.05 s, semi-implicit Euler."""
    g = torch.Generator().manual_seed(seed)
    x = torch.stack([torch.rand(n, generator=g) * 6 - 3, torch.randn(n, generator=g)], -1)
    u = torch.randn(n, 1, generator=g)
    rate = x[:, 1] + 0.05 * (-9.81 * torch.sin(x[:, 0]) - 0.1 * x[:, 1] + u[:, 0])
    return x, u, torch.stack([x[:, 0] + 0.05 * rate, rate], -1)


def test_state_rows_recovered_exactly_when_the_lift_can_fit_them() -> None:
    torch.manual_seed(0)
    model = KoopmanModel(state_dim=2, action_dim=1, latent_dim=6, hidden=16, blocks=1)
    x, u, _ = _pendulum(800)
    A, B = torch.randn(6, 6) * 0.3, torch.randn(6, 1)
    with torch.no_grad():
        x_next = model.normalizer.denormalize((model.encode(x) @ A.T + u @ B.T)[:, :2])
    fit = refit_linear_operators(model, x, u, x_next, ridge=0.0)
    torch.testing.assert_close(fit.A.weight[:2], A[:2], atol=1e-4, rtol=0)
    torch.testing.assert_close(fit.B.weight[:2], B[:2], atol=1e-4, rtol=0)
    assert fit.lift_net is not model.lift_net  # a copy; the original keeps its operators
    torch.testing.assert_close(fit.lift_net.state_dict(), model.lift_net.state_dict())


def test_refit_satisfies_the_normal_equations_and_beats_the_trained_operators() -> None:
    """On the pendulum (no lift fits it exactly): the residual is orthogonal to the features
    up to the ridge term, and the one-step latent error is below the original (A, B)'s."""
    torch.manual_seed(1)
    model = KoopmanModel(state_dim=2, action_dim=1, latent_dim=8, hidden=16, blocks=1)
    x, u, x_next = _pendulum(2000)
    ridge = 1e-3
    fit = refit_linear_operators(model, x, u, x_next, ridge=ridge)
    with torch.no_grad():
        z, z_next = model.encode(x).double(), model.encode(x_next).double()
        features = torch.cat([z, u.double()], -1)
        weights = torch.cat([fit.A.weight, fit.B.weight], -1).double()
        residual = z_next - features @ weights.T
        gram = features.T @ features
        kkt = features.T @ residual - ridge * gram.diagonal().mean() * weights.T
        assert kkt.abs().max() < 1e-3 * gram.diagonal().mean()  # float32 weights
        before = (z_next - model.step(z.float(), u).double()).square().mean()
        after = residual.square().mean()
    assert after < 0.5 * before


def test_ridge_regression_against_lstsq() -> None:
    g = torch.Generator().manual_seed(2)
    features, target = torch.randn(300, 5, generator=g), torch.randn(300, 3, generator=g)
    expected = torch.linalg.lstsq(features.double(), target.double()).solution.T
    torch.testing.assert_close(ridge_regression(features, target, 0.0), expected)


def test_refused_for_other_models_and_shapes() -> None:
    x, u, x_next = _pendulum(50)
    dkac = ControlAffineKoopmanModel(state_dim=2, action_dim=1, latent_dim=6, hidden=8,
                                     blocks=1)
    with pytest.raises(TkoopConfigError, match="does not step as"):
        refit_linear_operators(dkac, x, u, x_next)
    model = KoopmanModel(state_dim=2, action_dim=1, latent_dim=6, hidden=8, blocks=1)
    with pytest.raises(TkoopDataError, match="do not fit"):
        refit_linear_operators(model, x, u[:10], x_next)


def test_sampled_transitions_stay_inside_trajectories(tmp_path) -> None:
    """A real dataset of three trajectories (a pendulum rolled out): every (x_t, x_{t+1})
    pair is consecutive within one trajectory, and sampling stops at whole trajectories."""
    from tensordict import TensorDict

    from tkoop.data import DatasetMeta, TrajectoryDataset
    from tkoop.models.least_squares import sample_transitions

    lengths, rows = [5, 7, 4], []
    for traj, length in enumerate(lengths):
        x = torch.zeros(length, 2)
        x[:, 0] = torch.arange(length) + 100 * traj  # encodes (trajectory, step)
        rows.append(TensorDict(state=x, action=torch.zeros(length, 1),
                               traj_id=torch.full((length,), traj),
                               step=torch.arange(length), batch_size=[length]))
    meta = DatasetMeta(kind="initial", robot="go2", terrain="flat",
                       state_layout={"dim": 2, "fields": [["x", 2]]}, action_dim=1)
    data = TrajectoryDataset.create(tmp_path / "d", meta, rows[0][0].exclude("traj_id", "step"),
                                    capacity=sum(lengths))
    for traj in rows:
        data.extend(traj.exclude("traj_id", "step")[None],
                    torch.ones(1, traj.shape[0], dtype=torch.bool))
    x0, u0, x1 = sample_transitions(data, torch.arange(3), count=5, seed=0, chunk=2)
    order = torch.randperm(3, generator=torch.Generator().manual_seed(0)).tolist()
    taken = []
    for traj in order:  # whole trajectories until >= 5 transitions
        taken.append(traj)
        if sum(lengths[t] - 1 for t in taken) >= 5:
            break
    assert x0.shape[0] == sum(lengths[t] - 1 for t in taken)
    assert set((x0[:, 0] // 100).long().tolist()) == set(taken)
    torch.testing.assert_close(x1[:, 0] - x0[:, 0], torch.ones(x0.shape[0]))  # consecutive
    assert u0.shape == (x0.shape[0], 1)
