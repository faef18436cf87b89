"""Reference tracking: open-loop replay of recorded actions, noisy starts, pushes, D_incre."""

from __future__ import annotations

import torch
from _gait import gait_references as _references
from tensordict import TensorDict

from tkoop.data.collect import add_reference_noise
from tkoop.tracking import (
    TrackingConfig,
    function_controller,
    make_tracking_env,
    replay_controller,
    track,
)


def test_replay_from_the_exact_state_tracks_the_reference() -> None:
    refs = _references(noise=0.0)
    env = make_tracking_env("go2", 4, steps=30)
    out = track(env, replay_controller, refs, TrackingConfig(steps=30, start_index=5),
                eps_fail=0.16, progress=False)
    metrics = out.metrics
    assert metrics["T_sur"] == 30
    assert metrics["E_JrPE"] < 1e-3 and metrics["E_RPE"] < 1e-3
    # walking on its feet the whole time: no fall, survival with falls = T_sur
    assert metrics["fall_share"] == 0 and metrics["T_sur_or_fall"] == 30
    assert out.data.batch_size == torch.Size([4, 31])
    assert out.valid.all()
    env.close()


def test_noise_and_pushes_make_tracking_harder() -> None:
    refs = _references(noise=0.05)
    errors = {}
    for push in (0.0, 2.0):
        env = make_tracking_env("go2", 4, steps=40)
        cfg = TrackingConfig(steps=40, start_index=5, push_velocity=push, push_interval_s=0.2)
        errors[push] = track(env, replay_controller, refs, cfg, eps_fail=0.16,
                             progress=False).metrics
        env.close()
    assert errors[0.0]["E_JrPE"] > 1e-3  # the noisy start shows
    assert errors[2.0]["E_RLVE"] > 2 * errors[0.0]["E_RLVE"]  # kicks of up to 2 m/s


def test_mpc_policy_runs_as_a_collector_policy() -> None:
    """TransformedEnv(LeggedEnv, ReferenceWindow) + KoopmanMPCPolicy inside a TorchRL Collector."""
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import check_env_specs

    from tkoop.control.policy import KoopmanMPCPolicy, as_policy_module
    from tkoop.envs.reference import ReferenceWindow
    from tkoop.models import KoopmanModel

    refs = _references(noise=0.0, n=3, length=40)
    base = make_tracking_env("go2", 3, steps=40)
    env = TransformedEnv(base, ReferenceWindow(refs["state"], horizon=4, start_index=0))
    check_env_specs(env)
    torch.manual_seed(0)
    model = KoopmanModel(35, 12, 48, hidden=16, blocks=1,
                         state_mean=refs["state"].reshape(-1, 35).mean(0),
                         state_std=refs["state"].reshape(-1, 35).std(0).clamp_min(1e-3))
    policy = as_policy_module(KoopmanMPCPolicy(model, 4, torch.as_tensor(base.robot.u_min),
                                               torch.as_tensor(base.robot.u_max), R=1e-2))
    collector = Collector(env, policy, frames_per_batch=15, total_frames=15,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.batch_size == torch.Size([3, 5])
    # the collected first action is the MPC's answer for the collected state and window
    fresh = KoopmanMPCPolicy(model, 4, torch.as_tensor(base.robot.u_min),
                             torch.as_tensor(base.robot.u_max), R=1e-2)
    torch.testing.assert_close(fresh(batch["state"][:, 0], batch["reference"][:, 0]),
                               batch["action"][:, 0], atol=1e-5, rtol=0)
    # the window moves with time: at step 2 it starts at reference index 3
    torch.testing.assert_close(batch["reference"][:, 2, 0], refs["state"][:, 3])


def _joint_error(out: dict, refs, cfg: TrackingConfig) -> torch.Tensor:
    """(N, steps + 1) per-state joint error of the tracking data against the clean R,
    computed from the stored states (state s = k + 1 follows step k)."""
    span = slice(cfg.start_index, cfg.start_index + cfg.steps + 1)
    return (out.data["state"][..., :12] - refs["state"][:, span, :12]).abs().mean(-1)


def test_failure_margin_keeps_exactly_that_many_states_after_the_failing_one() -> None:
    """Robot 0 is driven off its reference from step 10: it fails at the first state whose
    joint error exceeds eps_fail, T_sur counts the states before it, and D_incre keeps that
    state plus exactly ``failure_margin`` more; the other robots keep everything."""
    refs = _references(noise=0.0)
    cfg = TrackingConfig(steps=50, start_index=5, failure_margin=7)
    calls = {"k": 0}

    def off_course(td):
        action = td["ref_action"].clone()
        if calls["k"] >= 10:
            action[0] += 0.6  # every joint of robot 0 to a far target
        calls["k"] += 1
        return action

    env = make_tracking_env("go2", 4, steps=cfg.steps)
    out = track(env, function_controller(off_course), refs, cfg, eps_fail=0.16, progress=False)
    env.close()
    error = _joint_error(out, refs, cfg)
    t_sur = out.per_robot["T_sur"]
    first_bad = int((error[0, 1:] > 0.16).float().argmax()) + 1  # state index, by hand
    assert 10 < first_bad < cfg.steps and int(t_sur[0]) == first_bad - 1
    assert bool((error[0, 1:first_bad] <= 0.16).all())
    kept = out.valid[0].nonzero().squeeze(-1)
    assert kept.tolist() == list(range(first_bad + cfg.failure_margin + 1))
    assert bool(out.valid[1:].all()) and t_sur[1:].tolist() == [cfg.steps] * 3


def test_an_unstable_simulation_fails_the_robot_and_never_enters_the_data() -> None:
    """Robot 1's simulation blows up at step 8 (a joint speed of 1e4 rad/s): the env puts it
    back on the standing pose; tracking marks it failed at that step and drops the restart
    and everything after it from D_incre."""
    refs = _references(noise=0.0)
    cfg = TrackingConfig(steps=30, start_index=5, failure_margin=10)
    env = make_tracking_env("go2", 4, steps=cfg.steps)
    calls = {"k": 0}

    def breaking(td):
        if calls["k"] == 8:
            env._phys[1, env._qvel.start + 6] = 1e4
        calls["k"] += 1
        return td["ref_action"]

    out = track(env, function_controller(breaking), refs, cfg, eps_fail=0.16, progress=False)
    env.close()
    assert out.per_robot["T_sur"].tolist() == [30, 8, 30, 30]
    assert out.metrics["unstable_share"] == 0.25
    assert out.valid[1].nonzero().squeeze(-1).tolist() == list(range(9))
    # state 9 is the restart on the standing pose: far from the walking reference
    assert float(_joint_error(out, refs, cfg)[1, 9]) > float(_joint_error(out, refs, cfg)[1, 8])
    assert bool(out.valid[[0, 2, 3]].all())


def test_reference_box_confines_the_mpc_to_each_references_action_range() -> None:
    """bounds="reference": every MPC action lies in its own reference's [min, max] action
    range (computed here from the references), which is narrower than the joint range."""
    from tkoop.control.policy import KoopmanMPCPolicy
    from tkoop.models import KoopmanModel
    from tkoop.tracking import mpc_controller

    refs = _references(noise=0.0, n=3, length=40)
    env = make_tracking_env("go2", 3, steps=20)
    torch.manual_seed(0)
    model = KoopmanModel(35, 12, 48, hidden=16, blocks=1,
                         state_mean=refs["state"].reshape(-1, 35).mean(0),
                         state_std=refs["state"].reshape(-1, 35).std(0).clamp_min(1e-3))
    policy = KoopmanMPCPolicy(model, 4, torch.as_tensor(env.robot.u_min),
                              torch.as_tensor(env.robot.u_max), R=1e-2)
    actions = []
    controller = mpc_controller(policy)

    def recording(td):
        actions.append(controller(td))
        return actions[-1]
    recording.reset, recording.qp_counts = controller.reset, controller.qp_counts
    cfg = TrackingConfig(steps=20, start_index=2, horizon=4, bounds="reference")
    out = track(env, recording, refs, cfg, eps_fail=10.0, progress=False)
    env.close()
    acts = torch.stack(actions, 1)  # (3, 20, 12)
    low, high = refs["action"].amin(1), refs["action"].amax(1)
    assert bool((acts >= low[:, None] - 1e-6).all() and (acts <= high[:, None] + 1e-6).all())
    assert bool(((high - low) < torch.as_tensor(env.robot.u_max - env.robot.u_min)).all())
    # an untrained model pushes against the box: some actions sit on a reference bound
    on_bound = ((acts - low[:, None]).abs() < 1e-6) | ((acts - high[:, None]).abs() < 1e-6)
    assert float(on_bound.float().mean()) > 0.05
    assert out.metrics["qp_unconverged_share"] == 0.0


def test_start_state_reproduces_the_noisy_reference_state_quadruped_and_humanoid() -> None:
    """start_state turns x_hat (the paper's state, no orientation for humanoids) back into
    MuJoCo's qpos/qvel: resetting onto it gives back x_hat itself (for H1 the orientation,
    absent from x, comes from the reference's MuJoCo state), so the noise is what starts."""
    from tkoop.tracking import start_state

    for robot in ("go2", "h1"):
        env = make_tracking_env(robot, 3, steps=10)
        td = env.reset()
        rows = [td]
        for _ in range(4):
            td = env.rand_step(td)["next"]
            rows.append(td)
        refs = torch.stack([r.select("state", "mj_state", "command") for r in rows], 1)
        noise = add_reference_noise(refs["state"], 0.05, seed=1)
        if not env.layout.with_orientation:  # humanoids: x holds no quaternion to noise
            assert noise.shape[-1] == 2 * env.spec.num_joints + 7
        refs.set("state_noisy", noise)
        qpos, qvel = start_state(env, refs, 3)
        out = env.reset(TensorDict(qpos=qpos, qvel=qvel, batch_size=[3]), set_state=True)
        expected = refs["state_noisy"][:, 3].clone()
        if env.layout.with_orientation:  # the quaternion is renormalised
            sl = env.layout.slices()["base_quat"]
            expected[:, sl] = expected[:, sl] / expected[:, sl].norm(dim=-1, keepdim=True)
        torch.testing.assert_close(out["state"], expected, atol=1e-5, rtol=1e-5)
        env.close()
