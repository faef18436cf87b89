"""Learning through the MPC (tkoop.control.learning): gradients of the imitation loss against
float64 central differences and against cvxpylayers, and recovery of a known cost."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch
from markdown_tables import flat_md
from recipe_modules import recipe_module

from tkoop import TkoopConfigError
from tkoop.algorithms import dagger_through_mpc
from tkoop.control import solve_mpc
from tkoop.control.learning import (
    Demonstrations,
    ImitationConfig,
    LearnedMPCCost,
    MPCImitationLoss,
    demonstrations,
    fit_through_mpc,
)
from tkoop.models import KoopmanModel

N_STATE, M, H = 3, 2, 4


def _model(seed: int = 0) -> KoopmanModel:
    """A small float64 Koopman model with stable, well-actuated operators."""
    torch.manual_seed(seed)
    model = KoopmanModel(N_STATE, M, latent_dim=5, hidden=8, blocks=1).double()
    with torch.no_grad():
        q, _ = torch.linalg.qr(torch.randn(5, 5, dtype=torch.float64))
        model.A.weight.copy_(0.9 * q)
        model.B.weight.copy_(0.5 * torch.randn(5, M, dtype=torch.float64))
    return model


def _batch(model: KoopmanModel, k: int = 16, seed: int = 1) -> dict:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(k, N_STATE, generator=g, dtype=torch.float64)
    return dict(state=x, reference=torch.randn(k, H, N_STATE, generator=g, dtype=torch.float64),
                action=0.3 * torch.randn(k, M, generator=g, dtype=torch.float64),
                action_prev=0.3 * torch.randn(k, M, generator=g, dtype=torch.float64),
                action_low=-0.6 * torch.ones(k, M, dtype=torch.float64),
                action_high=0.6 * torch.ones(k, M, dtype=torch.float64))


def _loss(model, cost) -> MPCImitationLoss:
    return MPCImitationLoss(model, cost, H, action_scale=torch.full((M,), 0.3),
                            u_min=-torch.ones(M), u_max=torch.ones(M))


def _td(batch: dict):
    from tensordict import TensorDict

    return TensorDict(batch, batch_size=[batch["state"].shape[0]])


def _value(loss, td) -> float:
    """The imitation loss as a float, without building a graph (finite differences)."""
    with torch.no_grad():
        return float(loss(td)["loss_imitation"])


def test_cost_gradients_match_central_differences() -> None:
    model = _model()
    cost = LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=0.02, fix_scale=False)
    with torch.no_grad():
        cost.log_q.copy_(torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64))
    loss = _loss(model, cost)
    td = _td(_batch(model))
    value = loss(td)["loss_imitation"]
    value.backward()
    params = [cost.log_q, cost.log_r, cost.log_s]
    grads = [p.grad.clone() for p in params]
    assert all(g.abs().max() > 1e-6 for g in grads)  # every weight matters here
    eps = 1e-6
    for p, g in zip(params, grads):
        flat = p.data.view(-1)
        for i in range(flat.numel()):
            old = float(flat[i])
            flat[i] = old + eps
            up = _value(loss, td)
            flat[i] = old - eps
            down = _value(loss, td)
            flat[i] = old
            assert (up - down) / (2 * eps) == pytest.approx(float(g.view(-1)[i]), rel=1e-5,
                                                            abs=1e-9)


def test_model_gradients_match_central_differences() -> None:
    model = _model()
    loss = _loss(model, LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=0.02))
    td = _td(_batch(model))
    loss(td)["loss_imitation"].backward()
    for weight, index in ((model.A.weight, (1, 3)), (model.B.weight, (4, 1)),
                          (model.lift_net.initial.weight, (2, 0))):
        old = float(weight.data[index])
        weight.data[index] = old + 1e-6
        up = _value(loss, td)
        weight.data[index] = old - 1e-6
        down = _value(loss, td)
        weight.data[index] = old
        assert (up - down) / 2e-6 == pytest.approx(float(weight.grad[index]), rel=1e-4,
                                                   abs=1e-9)


def test_torch_backend_gradients_agree_with_cvxpylayers() -> None:
    model = _model()
    cost = LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=0.02, fix_scale=False)
    batch = _batch(model, k=4)
    batch["action_low"] = -torch.ones(4, M, dtype=torch.float64)  # = the shared box,
    batch["action_high"] = torch.ones(4, M, dtype=torch.float64)  # which cvxpylayers takes
    torch_u0 = _loss(model, cost).first_actions(_td(batch))
    upstream = torch.randn(torch_u0.shape, generator=torch.Generator().manual_seed(3),
                           dtype=torch.float64)
    grads_torch = torch.autograd.grad((torch_u0 * upstream).sum(),
                                      [cost.log_q, cost.log_r, cost.log_s])
    # the same first actions and gradients through the cvxpy definition (SCS, eps 1e-10)
    A, B = (w.detach() for w in model.operators())
    z0 = model.encode(batch["state"]).detach()
    ref = model.normalizer.normalize(batch["reference"])
    w = cost.weights()
    U = solve_mpc(A, B, z0, ref, w["Q"], w["R"], w["Q"], -torch.ones(M, dtype=torch.float64),
                  torch.ones(M, dtype=torch.float64), backend="cvxpylayers", S=w["S"],
                  u_prev=batch["action_prev"])
    torch.testing.assert_close(U[:, 0], torch_u0.detach(), rtol=1e-5, atol=1e-6)
    grads_cvx = torch.autograd.grad((U[:, 0] * upstream).sum(),
                                    [cost.log_q, cost.log_r, cost.log_s])
    for got, want in zip(grads_torch, grads_cvx):
        torch.testing.assert_close(got, want, rtol=1e-3, atol=1e-5)


def test_fitting_recovers_the_cost_that_made_the_demonstrations() -> None:
    model = _model()
    for p in model.parameters():
        p.requires_grad_(False)
    true = LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=1e-4)
    with torch.no_grad():
        true.log_q.copy_(torch.tensor([4.0, 1.0, 0.25], dtype=torch.float64).log())
    batch = _batch(model, k=64, seed=5)
    batch["action"] = _loss(model, true).first_actions(_td(batch)).detach()  # demonstrations
    cost = LearnedMPCCost(N_STATE, M, Q=1.0, R=1e-3, S=1e-4)
    loss = _loss(model, cost)
    optim = torch.optim.Adam(cost.parameters(), lr=0.1)
    first = _value(loss, _td(batch))
    for _ in range(150):
        optim.zero_grad()
        value = loss(_td(batch))["loss_imitation"]
        value.backward()
        optim.step()
    assert float(value.detach()) < 1e-3 * first
    got, want = cost.weights(), true.weights()
    torch.testing.assert_close(got["Q"], want["Q"], rtol=0.1, atol=0.0)
    torch.testing.assert_close(got["R"], want["R"], rtol=0.1, atol=0.0)


def test_demonstrations_from_references_and_bad_input() -> None:
    from tensordict import TensorDict

    x = torch.arange(2 * 10 * N_STATE, dtype=torch.float64).reshape(2, 10, N_STATE)
    u = torch.arange(2 * 10 * M, dtype=torch.float64).reshape(2, 10, M)
    demos = demonstrations(TensorDict(state=x, action=u, batch_size=[2, 10]), horizon=3)
    assert len(demos) == 2 * 6  # steps 1..6 have 3 states after them in 10
    assert torch.equal(demos.state[7], x[1, 2]) and torch.equal(demos.action_prev[7], u[1, 1])
    assert torch.equal(demos.reference[7], x[1, 3:6])
    assert torch.equal(demos.action_low[7], u[1].amin(0))
    with pytest.raises(TkoopConfigError, match="positive"):
        LearnedMPCCost(N_STATE, M, R=0.0)


def test_dagger_recorder_keeps_the_visited_states_labelled_by_the_expert() -> None:
    """On the real Go2, replay drives robot 0 off course from step 10 so that it fails:
    the recorder's demonstrations are the tracked states (``data``) of every stride-th step
    before each robot's failure, in robot-major order, with the window and box the
    controller saw, the previously applied action (joint positions at step 0) and the
    expert's label at that state."""
    from _gait import gait_references

    from tkoop.control.learning import DemonstrationRecorder
    from tkoop.errors import TkoopDataError
    from tkoop.tracking import TrackingConfig, function_controller, make_tracking_env, track

    refs = gait_references(noise=0.02, n=3, length=50)
    cfg = TrackingConfig(steps=30, start_index=4, horizon=4)
    calls = {"k": 0}

    def off_course(td):
        action = td["ref_action"].clone()
        if calls["k"] >= 10:
            action[0] += 0.6
        calls["k"] += 1
        return action

    expert = lambda td: 2.0 * td["state"][:, :12] + 0.5  # a label that depends on the state
    recorder = DemonstrationRecorder(function_controller(off_course), expert, action_dim=12)
    with pytest.raises(TkoopDataError, match="track with this controller first"):
        recorder.demonstrations(torch.full((3,), 30))
    assert recorder.qp_counts() is None
    env = make_tracking_env("go2", 3, steps=cfg.steps)
    out = track(env, recorder, refs, cfg, eps_fail=0.16, progress=False)
    env.close()
    t_sur = out.per_robot["T_sur"].long()
    assert 10 <= int(t_sur[0]) < 30 and t_sur[1:].tolist() == [30, 30]
    demos = recorder.demonstrations(t_sur, stride=3)
    expected = [(i, k) for i in range(3) for k in range(0, 30, 3) if k < int(t_sur[i])]
    assert len(demos) == len(expected)
    data, low = out.data, refs["action"].amin(1)
    for d, (i, k) in enumerate(expected):
        state = data["state"][i, k]  # state s = k is what step k's controller saw
        assert torch.equal(demos.state[d], state)
        assert torch.equal(demos.action[d], 2.0 * state[:12] + 0.5)
        prev = state[:12] if k == 0 else data["action"][i, k - 1]
        assert torch.equal(demos.action_prev[d], prev)
        t = cfg.start_index + k
        assert torch.equal(demos.reference[d], refs["state_noisy"][i, t + 1:t + 5])
        assert torch.equal(demos.action_low[d], low[i])
    both = demos.cat(demos)
    assert len(both) == 2 * len(demos) and torch.equal(both.state[len(demos)], demos.state[0])
    with pytest.raises(TkoopDataError, match="before a failure"):
        recorder.demonstrations(torch.zeros(3))


def test_jacobi_scaled_qp_gives_the_same_loss_and_cost_gradients(monkeypatch) -> None:
    """qp_scaling reaches the box QP the loss solves (its solver iterates on D H D), and
    changes how the QP is solved, not the QP: the imitation loss and its gradient match the
    unscaled solve (the humanoid suites track with jacobi)."""
    import tkoop.control.learning as learning

    scaled: list[bool] = []  # per MPC the loss builds: did its solver get a Jacobi scale D?

    class RecordingMPC(learning.LinearMPC):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            scaled.append(self.solver.scale is not None)

    monkeypatch.setattr(learning, "LinearMPC", RecordingMPC)
    model = _model()
    td = _td(_batch(model))
    results = []
    for scaling in ("none", "jacobi"):
        cost = LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=0.02, fix_scale=False)
        loss = MPCImitationLoss(model, cost, H, action_scale=torch.full((M,), 0.3),
                                u_min=-torch.ones(M), u_max=torch.ones(M), qp_scaling=scaling)
        value = loss(td)["loss_imitation"]
        value.backward()
        results.append((float(value.detach()), cost.log_q.grad.clone(), cost.log_r.grad.clone()))
    assert scaled == [False, True]
    (v0, q0, r0), (v1, q1, r1) = results
    assert v1 == pytest.approx(v0, rel=1e-7)
    torch.testing.assert_close(q1, q0, rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(r1, r0, rtol=1e-5, atol=1e-9)
    with pytest.raises(TkoopConfigError, match="qp_scaling"):
        MPCImitationLoss(model, cost, H, action_scale=torch.full((M,), 0.3),
                         u_min=-torch.ones(M), u_max=torch.ones(M), qp_scaling="ruiz")


def _learning_run(rows: dict[str, dict[str, tuple[float, float]]],
                  action_error: dict[str, float]) -> dict:
    """rows: name -> {protocol: (T_sur, interval half-width)}; action_error: plain E_JrAE."""
    return {"rows": {name: {"label": name, "E_pre": {"1": 0.17, "15": 0.24}, "tracking": {
        push: {"T_sur": t, "T_sur_ci": [t - w, t + w], "E_JrPE": 0.02,
               "E_JrAE": action_error[name] + (5.0 if push != "0.0" else 0.0)}
        for push, (t, w) in protocols.items()}} for name, protocols in rows.items()}}


def test_the_judge_needs_intervals_apart_a_lower_action_error_and_every_seed(tmp_path) -> None:
    """recipes/mpc_learning/judge.py, the issue's rule on hand-made runs. 'cost' gains under
    the 2 m/s push in seeds 0 and 1 (intervals apart, plain E_JrAE 20 < 30) and not plainly
    (its plain interval touches Ours': 163 - 1 = 160 + 2 is not above); 'model' is apart
    but acts worse (35 > 30; its push E_JrAE, 25, is not the one judged)."""
    judge_main = recipe_module("mpc_learning/judge.py").main

    def write(seed: int, cost_push: float) -> None:
        folder = tmp_path / f"seed{seed}" / "mpc_learning"
        folder.mkdir(parents=True, exist_ok=True)
        run = _learning_run({"incremental": {"0.0": (160.0, 2.0), "2.0": (100.0, 3.0)},
                             "cost": {"0.0": (163.0, 1.0), "2.0": (cost_push, 2.0)},
                             "model": {"0.0": (180.0, 1.0), "2.0": (120.0, 1.0)}},
                            {"incremental": 30.0, "cost": 20.0, "model": 35.0})
        run["rows"]["model"]["tracking"]["2.0"]["E_JrAE"] = 25.0
        (folder / "metrics.json").write_text(json.dumps(run))

    write(0, 110.0)
    write(1, 106.0)
    text = flat_md(judge_main([str(tmp_path)]).read_text())
    assert "| 0 | cost | 0.0 | 163.0 [162.0, 164.0] | 160.0 [158.0, 162.0] | +3.0 | " \
        "20.0 / 30.0 | no |" in text
    assert "| 0 | cost | 2.0 | 110.0 [108.0, 112.0] | 100.0 [97.0, 103.0] | +10.0 |  | " \
        "**yes** |" in text
    assert "| 0 | model | 0.0 | 180.0 [179.0, 181.0] | 160.0 [158.0, 162.0] | +20.0 | " \
        "35.0 / 30.0 | no |" in text
    # +10 and +6: mean +8.0, sd sqrt(8) = 2.8; gains in both seeds, but 2 of 3 seeds
    assert "| cost | 2.0 | 2 | +8.0 +- 2.8 | +10.0, +6.0 | -10.0 | 2 of 2 | " \
        "provisional (2 of 3 seeds) |" in text
    assert "| model | 2.0 | 2 | +20.0 +- 0.0 | +20.0, +20.0 | +5.0 | 0 of 2 | not met |" in text
    assert "| cost | 2.0 | 2 | +8.0 +- 2.8 | +10.0, +6.0 | -10.0 | 2 of 2 | **met** |" \
        in flat_md(judge_main([str(tmp_path), "--min-seeds", "2"]).read_text())
    write(2, 104.0)  # 104 - 2 = 102 < 103: overlaps in the third seed
    text = flat_md(judge_main([str(tmp_path)]).read_text())
    assert "| cost | 2.0 | 3 | +6.7 +- 3.1 | +10.0, +6.0, +4.0 | -10.0 | 2 of 3 | not met |" \
        in text
    assert (tmp_path / "mpc_learning.csv").read_text().count("\n") == 13  # header + 3 x 4
    assert "E_JrAE_plain" in (tmp_path / "mpc_learning.csv").read_text().splitlines()[0]
    run = json.loads((tmp_path / "seed0" / "mpc_learning" / "metrics.json").read_text())
    del run["rows"]["incremental"]
    (tmp_path / "seed0" / "mpc_learning" / "metrics.json").write_text(json.dumps(run))
    with pytest.raises(SystemExit, match="no 'incremental' row"):
        judge_main([str(tmp_path)])
    for seed in (0, 1, 2):  # Ours alone: nothing to judge
        (tmp_path / f"seed{seed}" / "mpc_learning" / "metrics.json").write_text(json.dumps(
            _learning_run({"incremental": {"0.0": (160.0, 2.0)}}, {"incremental": 30.0})))
    with pytest.raises(SystemExit, match="no learned row beside 'incremental'"):
        judge_main([str(tmp_path)])


def _demos(batch: dict) -> Demonstrations:
    return Demonstrations(**{k: batch[k] for k in ("state", "reference", "action",
                                                  "action_prev", "action_low", "action_high")})


def test_dagger_matches_a_hand_rolled_aggregation_loop() -> None:
    """``dagger_through_mpc`` = fit on D, then per round fit on D U collect(r) with seed
    cfg.seed + r and a fresh Adam; the demonstrations are labelled by a known cost's MPC."""
    model = _model()
    for p in model.parameters():
        p.requires_grad_(False)
    true = LearnedMPCCost(N_STATE, M, Q=1.0, R=0.05, S=1e-4)

    def labelled(seed: int, k: int) -> Demonstrations:
        batch = _batch(model, k=k, seed=seed)
        batch["action"] = _loss(model, true).first_actions(_td(batch)).detach()
        return _demos(batch)

    cfg = ImitationConfig(steps=20, batch_size=16, lr_cost=0.1, seed=3)
    calls = []

    def collect(r: int):
        calls.append(r)
        return labelled(10 + r, 8), {"collected_T_sur": float(r)}

    cost = LearnedMPCCost(N_STATE, M, Q=1.0, R=1e-3, S=1e-4)
    history = dagger_through_mpc(_loss(model, cost), labelled(5, 16), cfg, rounds=2,
                                 collect=collect)
    by_hand = LearnedMPCCost(N_STATE, M, Q=1.0, R=1e-3, S=1e-4)
    demos, rows = labelled(5, 16), []
    for r in range(3):
        if r:
            demos = demos.cat(labelled(10 + r, 8))
        rows += fit_through_mpc(_loss(model, by_hand), demos, replace(cfg, seed=3 + r),
                                progress=False)
    assert calls == [1, 2]
    assert [(h["round"], h["demonstrations"]) for h in history[::3]] == \
        [(0, 16), (1, 24), (2, 32)]  # 3 history rows a round (steps 0, 10, 19)
    assert [h.get("collected_T_sur") for h in history[::3]] == [None, 1.0, 2.0]
    assert [h["loss_imitation"] for h in history] == [r["loss_imitation"] for r in rows]
    for name, value in cost.weights().items():
        torch.testing.assert_close(value, by_hand.weights()[name], rtol=0, atol=0)
    assert history[-1]["loss_imitation"] < history[0]["loss_imitation"]
    with pytest.raises(TkoopConfigError, match="collect"):
        dagger_through_mpc(_loss(model, cost), demos, cfg, rounds=1)
