"""World models and their losses against hand-written loops, gradcheck, exact-linear cases."""

from __future__ import annotations

import pathlib
from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict

from tkoop import TkoopConfigError, TkoopDataError
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.metrics import kstep_prediction_error
from tkoop.models import (
    ControlAffineKoopmanModel,
    DeltaDynamicsModel,
    DiagonalGMM,
    KoopmanModel,
    LocalKoopmanModel,
    as_tensordict_module,
)
from tkoop.objectives import DeltaMSELoss, KoopmanKStepLoss, ShiMengKStepLoss
from tkoop.rl.checkpoint import load_checkpoint
from tkoop.training import TrainConfig, train_world_model

N_STATE, N_ACT, N_LATENT, H, B = 5, 3, 9, 4, 6


def _slices(seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(state=torch.randn(B, H + 1, N_STATE, generator=g, dtype=torch.float64),
                      action=torch.randn(B, H + 1, N_ACT, generator=g, dtype=torch.float64),
                      batch_size=[B, H + 1])


def _stats() -> dict:
    return {"state_mean": torch.linspace(-1, 1, N_STATE), "state_std": torch.linspace(0.5, 2,
                                                                                     N_STATE)}


def _koopman(cls=KoopmanModel, **kw) -> KoopmanModel:
    torch.manual_seed(0)
    return cls(N_STATE, N_ACT, N_LATENT, hidden=8, blocks=2, **_stats(), **kw).double()


def _fitted_local() -> LocalKoopmanModel:
    model = _koopman(LocalKoopmanModel, num_clusters=3)
    model.gmm.fit(torch.randn(300, N_STATE), seed=0)
    return model.double()


def _hand_koopman(model, td, gamma, alpha, released=False):
    """Eq. 6 (or the released variant) with explicit loops over samples and steps."""
    x = (td["state"] - model.normalizer.mean) / model.normalizer.std
    u = td["action"]
    total_lin, total_rec, wsum = 0.0, 0.0, 0.0
    for h in range(1, H + 1):
        w = gamma ** h
        wsum += w
        lin_h, rec_h = 0.0, 0.0
        for b in range(B):
            z = model.encode_normalized(x[b, 0:1])
            prev = z
            for s in range(h):
                prev = z
                A, Bm = model.operators(x[b, 0:1])
                A, Bm = (A[0], Bm[0]) if A.ndim == 3 else (A, Bm)
                if isinstance(model, ControlAffineKoopmanModel):
                    v = model.control_gain(z[:, :N_STATE]) * u[b, s:s + 1]
                else:
                    v = u[b, s:s + 1]
                z = z @ A.T + v @ Bm.T
            target = model.encode_normalized(x[b, h:h + 1])
            if released:
                lin_h += ((z - target) ** 2).mean() / B
                rec_h += ((z[:, :N_STATE] - prev[:, :N_STATE]) ** 2).mean() / B
            else:
                lin_h += ((z - target) ** 2).sum() / B
                rec_h += ((z[:, :N_STATE] - x[b, h:h + 1]) ** 2).sum() / B
        total_lin += w * lin_h
        total_rec += w * rec_h
    norm = wsum if released else H
    return total_lin / norm, alpha * total_rec / norm


@pytest.mark.parametrize("make", [_koopman, lambda: _koopman(ControlAffineKoopmanModel),
                                  _fitted_local])
@pytest.mark.parametrize("released", [False, True])
def test_koopman_loss_equals_a_hand_written_loop(make, released: bool) -> None:
    model = make()
    td = _slices()
    out = KoopmanKStepLoss(model, gamma=0.9, alpha=0.3,
                           variant="released" if released else "paper")(td)
    lin, rec = _hand_koopman(model, td, 0.9, 0.3, released)
    torch.testing.assert_close(out["loss_linear"], lin, atol=1e-10, rtol=0)
    torch.testing.assert_close(out["loss_recon"], rec, atol=1e-10, rtol=0)


@pytest.mark.parametrize("normalize_main", [True, False])
def test_shi_meng_loss_equals_a_hand_written_loop(normalize_main: bool) -> None:
    model = _koopman()
    td = _slices(1)
    out = ShiMengKStepLoss(model, gamma=0.8, normalize_main=normalize_main)(td)
    x = model.normalizer.normalize(td["state"])
    z = model.encode_normalized(x[:, 0])
    main, aug, wsum = 0.0, 0.0, 0.0
    for i in range(H):
        z = z @ model.A.weight.T + td["action"][:, i] @ model.B.weight.T
        w = 0.8 ** i
        wsum += w
        main += w * ((z - model.encode_normalized(x[:, i + 1])) ** 2).mean()
        aug += ((model.encode_normalized(z[:, :N_STATE]) - z) ** 2).mean()
    main = main / wsum if normalize_main else main
    torch.testing.assert_close(out["loss_kstep"], main, atol=1e-10, rtol=0)
    torch.testing.assert_close(out["loss_reencode"], 0.5 * aug / wsum, atol=1e-10, rtol=0)


def test_delta_loss_equals_a_hand_written_loop() -> None:
    torch.manual_seed(0)
    model = DeltaDynamicsModel(N_STATE, N_ACT, hidden=8, blocks=1, **_stats(),
                               action_mean=torch.ones(N_ACT), action_std=torch.full((N_ACT,), 2.),
                               delta_mean=torch.zeros(N_STATE), delta_std=torch.full((N_STATE,),
                                                                                     0.1)).double()
    td = _slices(2)
    out = DeltaMSELoss(model)(td)
    x = (td["state"] - model.normalizer.mean) / model.normalizer.std
    total = 0.0
    for b in range(B):
        for t in range(H):
            inp = torch.cat([x[b, t], (td["action"][b, t] - 1.0) / 2.0])
            dn = model.delta_normalizer
            target = (x[b, t + 1] - x[b, t] - dn.mean) / dn.std
            total += ((model.net(inp) - target) ** 2).sum()
    torch.testing.assert_close(out["loss_delta"], total / (B * H * N_STATE), atol=1e-10, rtol=0)


def test_loss_gradients_pass_gradcheck() -> None:
    model = _koopman()
    loss = KoopmanKStepLoss(model, gamma=0.95, alpha=0.1)
    x0 = torch.randn(2, H + 1, N_STATE, dtype=torch.float64, requires_grad=True)
    u0 = torch.randn(2, H + 1, N_ACT, dtype=torch.float64, requires_grad=True)

    def f(x, u):
        out = loss(TensorDict(state=x, action=u, batch_size=[2, H + 1]))
        return out["loss_linear"] + out["loss_recon"]

    assert torch.autograd.gradcheck(f, (x0, u0), eps=1e-6, atol=1e-6)
    weight = model.A.weight

    def g(a):
        with torch.no_grad():
            weight.copy_(a)
        return f(x0.detach(), u0.detach())

    # d loss / d A by central differences against autograd
    model.zero_grad()
    f(x0.detach(), u0.detach()).backward()
    analytic = weight.grad.clone()
    base = weight.detach().clone()
    i, j, eps = 2, 3, 1e-6
    plus, minus = base.clone(), base.clone()
    plus[i, j] += eps
    minus[i, j] -= eps
    numeric = (g(plus) - g(minus)) / (2 * eps)
    g(base)
    assert float(analytic[i, j]) == pytest.approx(float(numeric.detach()), rel=1e-6, abs=1e-9)


def test_an_exactly_linear_system_has_zero_koopman_loss() -> None:
    """g' == 0, A = blockdiag(F, 0), B = [G; 0]: the lifted system is x+ = F x + G u."""
    model = _koopman()
    with torch.no_grad():
        model.lift_net.final.weight.zero_()
        model.lift_net.final.bias.zero_()
        model.normalizer.mean.zero_()
        model.normalizer.std.fill_(1.0)
    g = torch.Generator().manual_seed(3)
    F = torch.linalg.qr(torch.randn(N_STATE, N_STATE, generator=g, dtype=torch.float64))[0] * 0.9
    G = torch.randn(N_STATE, N_ACT, generator=g, dtype=torch.float64)
    with torch.no_grad():
        model.A.weight.zero_()
        model.A.weight[:N_STATE, :N_STATE] = F
        model.B.weight.zero_()
        model.B.weight[:N_STATE] = G
    u = torch.randn(B, H + 1, N_ACT, generator=g, dtype=torch.float64)
    x = [torch.randn(B, N_STATE, generator=g, dtype=torch.float64)]
    for t in range(H):
        x.append(x[-1] @ F.T + u[:, t] @ G.T)
    td = TensorDict(state=torch.stack(x, 1), action=u, batch_size=[B, H + 1])
    out = KoopmanKStepLoss(model)(td)
    assert float((out["loss_linear"] + out["loss_recon"]).detach()) < 1e-24
    torch.testing.assert_close(model.predict_states(td["state"][:, 0], u[:, :H]),
                               td["state"][:, 1:], atol=1e-12, rtol=0)


def test_lift_adds_latent_dims_and_warm_start_keeps_predictions() -> None:
    model = _koopman()
    fresh = model.lift(4)
    assert fresh.latent_dim == N_LATENT + 4 and fresh.A.weight.shape == (13, 13)
    assert torch.equal(fresh.normalizer.mean, model.normalizer.mean)
    warm = model.lift(4, warm_start=True).double()
    x0, u = torch.randn(3, N_STATE, dtype=torch.float64), torch.randn(3, H, N_ACT,
                                                                     dtype=torch.float64)
    torch.testing.assert_close(warm.predict_states(x0, u), model.predict_states(x0, u))
    with pytest.raises(TkoopConfigError):
        model.lift(0)
    with pytest.raises(TkoopConfigError, match="must exceed"):
        KoopmanModel(10, 2, 10)


def test_tensordict_module_one_step_prediction() -> None:
    model = _koopman()
    module = as_tensordict_module(model)
    td = module(TensorDict(state=torch.randn(4, N_STATE, dtype=torch.float64),
                           action=torch.randn(4, N_ACT, dtype=torch.float64), batch_size=[4]))
    expected = model.predict_states(td["state"], td["action"][:, None])[:, 0]
    torch.testing.assert_close(td["next_state_pred"], expected)


def test_gmm_recovers_separated_clusters() -> None:
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    labels = torch.arange(3).repeat_interleave(200)
    x = centres[labels] + 0.5 * torch.randn(600, 2, generator=g)
    gmm = DiagonalGMM(3, 2)
    gmm.fit(x, seed=1)
    found = gmm.assign(x)
    for k in range(3):  # each true cluster maps to one found cluster
        assert found[labels == k].unique().numel() == 1
    assert found.unique().numel() == 3
    with pytest.raises(TkoopDataError, match="not fitted"):
        DiagonalGMM(2, 2).assign(x)


def test_dkrl_operators_start_as_copies_of_t0s() -> None:
    """DKRL's K operators start where T(0)'s one operator does under the same seed: each A_k
    is A's orthogonal init and each B_k is B's nn.Linear init, U(+-1/sqrt(m))."""
    plain, local = _koopman(), _koopman(LocalKoopmanModel, num_clusters=3)
    for k in range(3):
        torch.testing.assert_close(local.A_k[k], plain.A.weight, rtol=0, atol=0)
        torch.testing.assert_close(local.B_k[k], plain.B.weight, rtol=0, atol=0)
    bound = 1 / N_ACT ** 0.5  # nn.Linear(m, n): kaiming_uniform_(a=sqrt(5)) on (n, m)
    largest = float(local.B_k.detach().abs().max())
    assert 0.5 * bound < largest <= bound  # not the (K, n, m) tensor's fan-in n*m


class _Frozen(torch.nn.Module):
    """Predicts x_t = x_0 for every step (identity normaliser)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        from tkoop.models import StateNormalizer

        self.normalizer = StateNormalizer(torch.zeros(dim), torch.ones(dim))

    def predict_states(self, x0, actions):
        return x0[:, None].expand(-1, actions.shape[1], -1)


def test_kstep_prediction_error_by_hand() -> None:
    """States ramp by c per step in every dim: a frozen model errs by c t at step t, so
    E_pre(k) = (1/(k n')) sum_t n' c t = c (k + 1) / 2."""
    c, n = 0.2, 4
    t = torch.arange(40, dtype=torch.float32)
    traj = TensorDict(state=(c * t)[:, None].expand(40, n).clone(), action=torch.zeros(40, 2),
                      batch_size=[40])
    errors = kstep_prediction_error(_Frozen(n), [traj], ks=(1, 3, 6, 15), stride=3)
    for k, value in errors.items():
        assert value == pytest.approx(c * (k + 1) / 2, rel=1e-5)


def _linear_dataset(path: pathlib.Path, num: int = 24, length: int = 40) -> TrajectoryDataset:
    g = torch.Generator().manual_seed(0)
    F = torch.linalg.qr(torch.randn(N_STATE, N_STATE, generator=g))[0] * 0.95
    G = 0.3 * torch.randn(N_STATE, N_ACT, generator=g)
    u = torch.randn(num, length, N_ACT, generator=g)
    x = [torch.randn(num, N_STATE, generator=g)]
    for k in range(length - 1):
        x.append(x[-1] @ F.T + u[:, k] @ G.T)
    meta = DatasetMeta(kind="initial", robot="linear", terrain="none",
                       state_layout={"dim": N_STATE}, action_dim=N_ACT)
    td = TensorDict(state=torch.stack(x, 1), action=u, batch_size=[num, length])
    ds = TrajectoryDataset.create(path, meta, td[0, 0], capacity=num * length)
    ds.extend(td)
    ds.update_statistics()
    return ds


def test_training_reduces_the_loss_and_retries_a_collapse(tmp_path: pathlib.Path) -> None:
    ds = _linear_dataset(tmp_path / "lin")
    mean, std = torch.tensor(ds.meta.state_mean), torch.tensor(ds.meta.state_std)

    def make():
        return KoopmanModel(N_STATE, N_ACT, N_LATENT, hidden=16, blocks=1, state_mean=mean,
                            state_std=std)

    cfg = TrainConfig(epochs=20, batch_size=16, seed=0)
    result = train_world_model(make, lambda m: KoopmanKStepLoss(m), ds, H, cfg, progress=False)
    losses = [row["loss"] for row in result.history]
    assert losses[-1] < 0.5 * losses[0] and not result.collapses

    calls = {"n": 0}

    class Exploding(KoopmanKStepLoss):
        def forward(self, td):
            out = super().forward(td)
            calls["n"] += 1
            if calls["n"] == 3:  # the first attempt's third minibatch diverges
                out["loss_linear"] = out["loss_linear"] * float("nan")
            return out

    result = train_world_model(make, lambda m: Exploding(m), ds, H, cfg, progress=False)
    assert len(result.collapses) == 1 and "collapsed" in result.collapses[0]
    assert result.epochs == 10 and len(result.history) == 10  # J halved


class _StopAfter:
    """A logger that stops the run (as a killed process would) after epoch ``epoch``, i.e.
    after that epoch's checkpoint was written."""

    def __init__(self, epoch: int) -> None:
        self.epoch = epoch

    def log_metrics(self, metrics: dict, step: int) -> None:
        if step == self.epoch:
            raise KeyboardInterrupt(f"stopped after epoch {step}")


def test_training_stopped_and_resumed_ends_bit_for_bit_like_one_run(tmp_path) -> None:
    """A run stopped after epoch 3 of 7 and resumed from its checkpoint gives the same
    parameters, optimiser moments and per-epoch losses as one uninterrupted run; across a
    collapse too (the retry's state is what is resumed); settings that changed are refused."""
    ds = _linear_dataset(tmp_path / "lin")
    mean, std = torch.tensor(ds.meta.state_mean), torch.tensor(ds.meta.state_std)

    def make():
        return KoopmanModel(N_STATE, N_ACT, N_LATENT, hidden=16, blocks=1, state_mean=mean,
                            state_std=std)

    calls = {"n": 0}

    class ExplodesOnce(KoopmanKStepLoss):  # the first attempt diverges at its 4th minibatch
        def forward(self, td):
            out = super().forward(td)
            calls["n"] += 1
            if calls["n"] == 4:
                out["loss_linear"] = out["loss_linear"] * float("nan")
            return out

    cfg = TrainConfig(epochs=14, batch_size=16, seed=3)
    straight = train_world_model(make, ExplodesOnce, ds, H, cfg, progress=False)
    assert len(straight.collapses) == 1 and straight.epochs == 7

    calls["n"], path = 0, tmp_path / "partial.pt"
    with pytest.raises(KeyboardInterrupt):
        train_world_model(make, ExplodesOnce, ds, H, cfg, progress=False, checkpoint=path,
                          logger=_StopAfter(3))
    saved = load_checkpoint(path)
    assert (saved["attempt"], saved["epoch"], saved["epochs"]) == (1, 3, 7)
    resumed = train_world_model(make, ExplodesOnce, ds, H, cfg, progress=False,
                                checkpoint=path)
    assert [r["loss"] for r in resumed.history] == [r["loss"] for r in straight.history]
    assert resumed.collapses == straight.collapses and resumed.epochs == 7
    for key, value in straight.model.state_dict().items():
        assert torch.equal(resumed.model.state_dict()[key], value), key
    # the finished state is kept: a call after the model was lost returns it, untrained
    again = train_world_model(make, ExplodesOnce, ds, H, cfg, progress=False, checkpoint=path)
    for key, value in straight.model.state_dict().items():
        assert torch.equal(again.model.state_dict()[key], value), key

    with pytest.raises(TkoopConfigError, match="other settings"):
        train_world_model(make, KoopmanKStepLoss, ds, H, replace(cfg, lr=2e-3),
                          progress=False, checkpoint=path)
    with pytest.raises(TkoopConfigError, match="another model"):
        train_world_model(lambda: KoopmanModel(N_STATE, N_ACT, N_LATENT + 2, hidden=16,
                                               blocks=1, state_mean=mean, state_std=std),
                          KoopmanKStepLoss, ds, H, cfg, progress=False, checkpoint=path)
    with pytest.raises(TkoopConfigError, match="other settings"):
        train_world_model(make, KoopmanKStepLoss, ds, H, replace(cfg, max_retries=0),
                          progress=False, checkpoint=path)
    with pytest.raises(TkoopConfigError, match="transitions"):
        train_world_model(make, KoopmanKStepLoss, _linear_dataset(tmp_path / "small", num=20),
                          H, cfg, progress=False, checkpoint=path)
    path.write_bytes(path.read_bytes()[:100])  # truncated by a crash outside save_checkpoint
    with pytest.raises(TkoopDataError, match="corrupt or truncated"):
        train_world_model(make, KoopmanKStepLoss, ds, H, cfg, progress=False, checkpoint=path)


def test_training_device_is_checked_and_followed(tmp_path) -> None:
    from tkoop.training import TrainConfig, resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(TkoopConfigError, match="unknown device"):
        TrainConfig(device="tpu9").validate()
    if not torch.cuda.is_available():
        with pytest.raises(TkoopConfigError, match="no CUDA device"):
            TrainConfig(device="cuda").validate()
