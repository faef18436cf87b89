"""The main-job demo and the benchmark script run end to end at tiny size."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

from tkoop import demo

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_demo_holds_the_standing_pose() -> None:
    result = demo.main(["--num-envs", "4", "--steps", "50"])
    assert result["falls"] == 0
    assert abs(result["base_height_end_m"] - result["base_height_start_m"]) < 0.02


def test_env_throughput_benchmark_prints_json_last() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "env_throughput.py"),
                          "--num-envs", "8", "--steps", "5", "--repeats", "2"],
                         check=True, capture_output=True, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    # both rates measured; the env's bookkeeping costs something, but not 100x the physics
    assert result["legged_env_steps_per_s"] > 0 and result["raw_rollout_steps_per_s"] > 0
    assert 0.01 < result["ratio"] < 10


def test_scaling_benchmark_prints_json_last() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "scaling.py"), "--steps",
                          "2", "--warmup", "1", "--robots", "4", "--sim-steps", "3",
                          "--shards", "2", "--shard-robots", "4", "--length", "5"],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert set(result["train_windows_per_s"]) == {"1 process x 2 threads",
                                                   "2 processes x 1 thread"}
    assert set(result["collect_robot_steps_per_s"]) == {"1 process x 2 threads",
                                                         "2 worker processes"}


def test_mpc_backward_benchmark_prints_json_last_and_gradients_agree() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "mpc_backward.py"),
                          "--sizes", "go2", "--batches", "3", "--cvx-batch-cap", "2",
                          "--threads", "1"], cwd=ROOT / "benchmarks",
                         check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    (row,) = result["rows"]
    assert result["benchmark"] == "mpc_backward"
    # implicit differentiation of the box QP against cvxpylayers' conic derivative
    assert row["grad_rel_deviation"] < 1e-3


def test_evaluation_scale_benchmark_prints_json_last() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "evaluation_scale.py"),
                          "--robots", "4", "8", "--steps", "2", "--threads", "1"],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    rows = result["rows"]
    # the latent size is the lifted model's own (KoopmanModel.lift), not the label asked for
    assert [r["n"] for r in rows] == [384, 384, 484, 584, 384, 384]
    assert [r["H"] for r in rows] == [16, 16, 16, 16, 8, 24]
    assert all(0 < r["s_per_control_step"] < 60 for r in rows)


def test_mpc_conditioning_benchmark_prints_json_last_and_every_solver_agrees() -> None:
    """The humanoid-like QP (B's columns at Flat-G1's strengths, held joints a point box):
    plain and Jacobi-scaled, with and without eliminating the held inputs, all solve every
    row and equal Clarabel; scaling lowers the condition number and the iterations."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "mpc_conditioning.py"),
                          "--batch", "4", "--cvx-rows", "1", "--threads", "1"],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    rows = {row["solver"]: row for row in result["rows"]}
    assert set(rows) == {"plain", "plain, eliminated", "jacobi", "jacobi, eliminated"}
    for row in rows.values():
        assert row["solved_share"] == 1.0 and row["deviation_vs_clarabel"] < 1e-5, row
    assert rows["jacobi"]["condition_number"] < rows["plain"]["condition_number"] / 100
    assert rows["jacobi, eliminated"]["iterations"] < rows["plain"]["iterations"]


def test_dkrl_rollout_benchmark_prints_json_last_and_both_rollouts_agree() -> None:
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "dkrl_rollout.py"),
                          "--batch", "16", "--horizon", "3", "--repeats", "1", "--threads", "1"],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert result["max_deviation"] == 0.0  # the sorted-slices candidate: the model's numbers


def test_seed_cost_benchmark_sums_a_committed_seed_by_hand() -> None:
    """benchmarks/seed_cost.py on the committed Flat-Go2 seed 0: each chain's cost is its
    summary's training seconds, the stage total counts the ablations' shared T(0) once, the
    rows' tracking seconds add up, and a run against itself has ratio 1."""
    run = ROOT / "results" / "flat-go2" / "cpu" / "seed0"
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "seed_cost.py"), str(run),
                          "--against", str(run)],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    result = json.loads(out.strip().splitlines()[-1])
    summaries = {p.stem: json.loads(p.read_text())["summary"]["train_seconds"]  # iterations' s
                 for p in (run / "chains").glob("*.json")}
    assert set(result["chains_core_s"]) == set(summaries)
    for chain, seconds in summaries.items():
        assert abs(result["chains_core_s"][chain] - seconds) < 0.5, chain  # lines round to 0.1 s
    ablation_t0 = json.loads((run / "chains" / "no_dim_increment.json").read_text())[
        "iterations"][0][-1]
    assert ablation_t0 == json.loads((run / "chains" / "no_data_increment.json").read_text())[
        "iterations"][0][-1]  # the two ablations share one T(0)
    training = result["stages_core_s"]["chains"]
    assert abs(training - (sum(summaries.values()) - ablation_t0)) < 1.0
    tracking = sum(json.loads(p.read_text())["row"]["tracking_seconds"]
                   for p in (run / "rows").glob("*.json"))
    assert abs(result["stages_core_s"]["evaluation_tracking"] - tracking) < 1e-6
    assert result["ratio_total"] == 1.0 and not result["threads_recorded"]
    assert 8.5 < result["total_core_hours"] < 9.5  # the ~9 core-hours a seed on record
