"""Tracking metrics of Appendix E.4 on hand-made trajectories with known answers."""

from __future__ import annotations

import math

import pytest
import torch
from markdown_tables import flat_md

from tkoop.metrics import (
    TrackingTrajectories,
    bootstrap_ci,
    ratio_bootstrap_ci,
    survival_steps,
    tracking_metrics,
    wilson_interval,
)

N, T, J = 3, 10, 4


def _zeros() -> TrackingTrajectories:
    quat = torch.zeros(N, T, 4)
    quat[..., 0] = 1.0
    return TrackingTrajectories(torch.zeros(N, T, J), torch.zeros(N, T, J), torch.zeros(N, T, 3),
                                quat, torch.zeros(N, T, 3), torch.zeros(N, T, 3))


def test_constant_offsets_give_their_size() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_pos += 0.05
    meas.joint_vel[:, :, 0] = 0.4  # one joint of four: mean 0.1
    meas.root_pos[..., 2] = 0.3  # one axis of three: 0.1
    meas.root_lin_vel[..., :] = 0.2
    meas.root_ang_vel[..., 1] = 0.6
    out = tracking_metrics(meas, ref, eps_fail=0.16)
    assert out["E_JrPE"] == pytest.approx(0.05)
    assert out["E_JrVE"] == pytest.approx(0.1)
    assert out["E_JrAE"] == pytest.approx(0.0)  # constant velocity offset: same acceleration
    assert out["E_RPE"] == pytest.approx(0.1)
    assert out["E_RLVE"] == pytest.approx(0.2)
    assert out["E_RAVE"] == pytest.approx(0.2)
    assert out["T_sur"] == T and out["full_length_rate"] == 1.0


def test_acceleration_is_the_finite_difference_of_velocity() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_vel[:] = torch.arange(T, dtype=torch.float32)[None, :, None] * 0.02  # 1 rad/s^2
    out = tracking_metrics(meas, ref, eps_fail=1.0, dt=0.02)
    assert out["E_JrAE"] == pytest.approx(1.0)


def test_quaternion_sign_does_not_count() -> None:
    ref, meas = _zeros(), _zeros()
    meas.root_quat = -meas.root_quat  # the same rotation
    assert tracking_metrics(meas, ref, 0.1)["E_ROE"] == pytest.approx(0.0)
    half = torch.tensor([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: |(0,1,0,0)-(1,0,0,0)| / 4
    meas.root_quat = half.expand(N, T, 4).clone()
    assert tracking_metrics(meas, ref, 0.1)["E_ROE"] == pytest.approx(0.5)


def test_survival_and_the_two_averages() -> None:
    ref, meas = _zeros(), _zeros()
    meas.joint_pos[0, 6:] = 1.0  # robot 0 fails at step 6
    meas.joint_pos[1, 0:] = 0.5  # robot 1 fails at once: T_sur 0, its first step still counts
    meas.joint_pos[2] = 0.1  # robot 2 never fails
    out = tracking_metrics(meas, ref, eps_fail=0.16)
    assert out.per_robot["T_sur"].tolist() == [6, 0, T]
    assert out["T_sur"] == pytest.approx((6 + 0 + T) / 3)
    # the paper's 1/(T J) over all T = 10 steps: robot 0 has 4 steps at 1.0 after failing
    assert out.per_robot["E_JrPE"].tolist() == pytest.approx([0.4, 0.5, 0.1])
    assert out["E_JrPE"] == pytest.approx(1.0 / 3)
    # survived steps only: robot 0 steps 0..5 error 0; robot 1 its first step 0.5; robot 2 0.1
    assert out.per_robot["E_JrPE_survived"].tolist() == pytest.approx([0.0, 0.5, 0.1])
    assert out["E_JrPE_survived"] == pytest.approx(0.2)
    assert out["full_length_rate"] == pytest.approx(1 / 3)
    assert survival_steps(torch.tensor([[0.1, 0.2, 0.1]]), 0.15).tolist() == [1]


def test_failed_at_ends_survival_early() -> None:
    """A robot flagged failed (e.g. its simulation went unstable) at step 3 survives 3
    steps even where its joint error stays small."""
    ref, meas = _zeros(), _zeros()
    meas.joint_pos[0, 6:] = 1.0
    out = tracking_metrics(meas, ref, eps_fail=0.16, failed_at=torch.tensor([T, 3, T]))
    assert out.per_robot["T_sur"].tolist() == [6, 3, T]


def test_bootstrap_interval_brackets_the_mean_and_shrinks_with_n() -> None:
    """The 95 % interval of a mean of N i.i.d. values has width about 2 x 1.96 sigma/sqrt(N)
    (normal approximation), and it holds the sample mean."""
    g = torch.Generator().manual_seed(0)
    for n in (64, 1024):
        values = torch.randn(n, generator=g, dtype=torch.float64) * 30 + 150
        low, high = bootstrap_ci(values)
        mean, sigma = float(values.mean()), float(values.std())
        assert low < mean < high
        assert high - low == pytest.approx(2 * 1.96 * sigma / n ** 0.5, rel=0.15)
    ref, meas = _zeros(), _zeros()
    meas.joint_pos[0] = 0.3  # one robot of three fails at once
    out = tracking_metrics(meas, ref, eps_fail=0.16)
    low, high = out["T_sur_ci"]
    assert low <= out["T_sur"] <= high and low >= 0 and high <= T


def test_ratio_interval_is_the_mean_interval_at_equal_weights_and_a_loop_otherwise() -> None:
    """Equal step counts: the pooled ratio is a plain mean, so the interval is bootstrap_ci's
    (same seeded draws). Unequal counts: the same draws, each resample's sum(a) / sum(b)
    computed by a hand loop, give the same percentiles."""
    g = torch.Generator().manual_seed(1)
    a = torch.rand(50, generator=g, dtype=torch.float64) * 10
    assert ratio_bootstrap_ci(a * 4, torch.full((50,), 4.0, dtype=torch.float64)) == \
        pytest.approx(bootstrap_ci(a), rel=1e-12)
    b = torch.randint(1, 500, (50,), generator=g).double()
    index = torch.randint(50, (2000, 50), generator=torch.Generator().manual_seed(0))
    ratios = torch.tensor([float(a[row].sum() / b[row].sum()) for row in index],
                          dtype=torch.float64)
    expected = torch.quantile(ratios, torch.tensor([0.025, 0.975], dtype=torch.float64))
    assert ratio_bootstrap_ci(a, b) == pytest.approx(expected.tolist(), rel=1e-12)
    with pytest.raises(ValueError, match="same"):
        ratio_bootstrap_ci(a, b[:10])


def test_wilson_interval_is_where_the_score_test_accepts() -> None:
    """Wilson's interval is the set of p with |k - n p| <= z sqrt(n p (1 - p)): its ends
    found by bisection on that inequality equal the closed form (222 of 256 robots, the
    Flat-G1 50M survival, gives [0.820, 0.903])."""
    z = 1.959964

    def accepted(p: float, k: int, n: int) -> bool:
        return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))

    def edge(inside: float, outside: float, k: int, n: int) -> float:
        for _ in range(100):
            mid = (inside + outside) / 2
            inside, outside = (mid, outside) if accepted(mid, k, n) else (inside, mid)
        return inside

    for k, n in ((222, 256), (3, 40), (1, 7)):
        low, high = wilson_interval(k, n)
        assert low == pytest.approx(edge(k / n, 0.0, k, n), abs=1e-9)
        assert high == pytest.approx(edge(k / n, 1.0, k, n), abs=1e-9)
    assert [round(v, 3) for v in wilson_interval(222, 256)] == [0.820, 0.903]
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0  # p inside
    with pytest.raises(ValueError, match="trials"):
        wilson_interval(5, 4)


def test_the_tracking_table_puts_the_falls_beside_t_sur(tmp_path) -> None:
    """T_sur_or_fall and the fall share in the markdown and CSV; blank for older metrics."""
    import csv

    from tkoop.metrics import METRICS
    from tkoop.reporting import write_tracking_table

    base = {**{k: 0.1 for k in METRICS}, "T_sur": 172.6, "T_sur_ci": [167.9, 177.2],
            "full_length_rate": 0.79}
    falls = {"fall_share": 0.5, "missed_fall_share": 0.25, "T_sur_or_fall": 61.74,
             "T_sur_or_fall_ci": [60.53, 62.98]}
    write_tracking_table({"new": {"plain": {**base, **falls}}, "old": {"plain": base}},
                         tmp_path / "table", "title")
    lines = flat_md((tmp_path / "table.md").read_text()).splitlines()
    assert lines[6].endswith("| 50% | 61.7 [60.5, 63.0] |")
    assert lines[7].endswith("|  |  |")
    rows = list(csv.DictReader((tmp_path / "table.csv").open()))
    assert float(rows[0]["T_sur_or_fall"]) == 61.74
    assert float(rows[0]["T_sur_or_fall_ci_low"]) == 60.53 and rows[1]["T_sur_or_fall"] == ""
