"""Reference tracking: open-loop replay of recorded actions, noisy starts, pushes, D_incre."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule

from tkoop.data.collect import add_reference_noise, collect_walking_trajectories
from tkoop.tracking import TrackingConfig, make_tracking_env, replay_controller, track


class _Gait(torch.nn.Module):
    def __init__(self, q0: torch.Tensor) -> None:
        super().__init__()
        self.q0 = q0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.q0 + 0.1 * torch.sin(3.0 * observation[:, 12:24].sum(-1, keepdim=True))


def _references(noise: float, n: int = 4, length: int = 60):
    env = make_tracking_env("go2", n, steps=length)
    policy = TensorDictModule(_Gait(torch.as_tensor(env.spec.default_pose)),
                              in_keys=["observation"], out_keys=["action"])
    refs = collect_walking_trajectories(env, policy, n, length, exploration="deterministic",
                                        progress=False)
    refs.set("state_noisy", add_reference_noise(refs["state"], noise, seed=7))
    env.close()
    return refs


def test_replay_from_the_exact_state_tracks_the_reference() -> None:
    refs = _references(noise=0.0)
    env = make_tracking_env("go2", 4, steps=30)
    out = track(env, replay_controller, refs, TrackingConfig(steps=30, start_index=5),
                eps_fail=0.16, progress=False)
    metrics = out["metrics"]
    assert metrics["T_sur"] == 30
    assert metrics["E_JrPE"] < 1e-3 and metrics["E_RPE"] < 1e-3
    assert out["data"].batch_size == torch.Size([4, 31])
    assert out["valid"].all()
    env.close()


def test_noise_and_pushes_make_tracking_harder() -> None:
    refs = _references(noise=0.05)
    errors = {}
    for push in (0.0, 2.0):
        env = make_tracking_env("go2", 4, steps=40)
        cfg = TrackingConfig(steps=40, start_index=5, push_velocity=push, push_interval_s=0.2)
        errors[push] = track(env, replay_controller, refs, cfg, eps_fail=0.16,
                             progress=False)["metrics"]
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
    low, high = torch.as_tensor(base.robot.u_min), torch.as_tensor(base.robot.u_max)
    assert ((batch["action"] >= low - 1e-6) & (batch["action"] <= high + 1e-6)).all()
    # the window moves with time: at step 2 it starts at reference index 3
    torch.testing.assert_close(batch["reference"][:, 2, 0], refs["state"][:, 3])
