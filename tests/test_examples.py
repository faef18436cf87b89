"""Every script in examples/ runs at a small size and prints what it promises."""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> str:
    out = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+\.\d+|-?\d+", text)]


def test_add_a_robot_stands() -> None:
    line = _run("add_a_robot.py", "--steps", "25", "--num-envs", "4").strip().splitlines()[-1]
    assert "ANYmal C: state dim 35, 12 joints" in line
    assert 0.4 < _numbers(line)[-1] < 0.6  # base height [m] holding the standing pose


def test_tracking_metrics_example() -> None:
    out = _run("tracking_metrics.py")
    assert "'E_RPE': 0.0" in out
    t_sur = _numbers(out.splitlines()[-1])
    assert t_sur[0] == 200 and 60 < t_sur[1] < 200  # the drifting robot fails after step 60


def test_koopman_on_own_data_learns() -> None:
    out = _run("koopman_on_own_data.py", "--steps", "150").splitlines()
    before, after = _numbers(out[-2].split(":", 1)[1]), _numbers(out[-1].split(":", 1)[1])
    assert after[1] < 0.8 * before[1]  # E_pre(1) (values alternate k, E_pre(k))


@pytest.mark.parametrize("script, args", [
    ("mpc_policy_in_collector.py", ("--train-steps", "100", "--frames", "40")),
    ("legged_env_with_own_policy.py", ("--num-envs", "8", "--frames", "800")),
])
def test_collector_examples(script: str, args: tuple[str, ...]) -> None:
    out = _run(script, *args).strip().splitlines()[-1]
    if script.startswith("mpc"):
        assert out.startswith("40 frames")
        mpc_error, idle_error = _numbers(out.split("|theta - theta*|")[1])[:2]
        assert mpc_error < idle_error  # the MPC tracks: closer than the pendulum left alone
    else:
        assert out.startswith("go2: 800 frames")


def test_learn_mpc_cost_recovers_the_experts_weights() -> None:
    lines = _run("learn_mpc_cost.py").strip().splitlines()
    before, after = _numbers(lines[1])[-2:]
    assert after < 0.01 * before  # the MPC reproduces the expert's first actions
    assert _numbers(lines[-1])[-1] < 0.05  # Q and R ratios within 5 % of the hidden ones
