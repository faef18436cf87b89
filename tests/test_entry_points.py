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
    summary's seconds, the stage total counts the ablations' shared T(0) once, and the
    rows' tracking seconds add up, Ours' and its last iteration's (one model) once."""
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
    rows = {p.stem: json.loads(p.read_text())["row"] for p in (run / "rows").glob("*.json")}
    assert rows["incremental"]["selected_iteration"] == 2 == rows["incremental_all"][
        "selected_iteration"]  # one model, one cached tracking: counted once
    assert rows["incremental"]["tracking_seconds"] == rows["incremental_all"]["tracking_seconds"]
    tracking = sum(r["tracking_seconds"] for name, r in rows.items() if name != "incremental_all")
    assert abs(result["stages_core_s"]["evaluation_tracking"] - tracking) < 1e-6
    assert result["ratio_total"] == 1.0 and not result["threads_recorded"]
    assert 8.5 < result["total_core_hours"] < 9.5  # the ~9 core-hours a seed on record


def _seed_cost_run(root: pathlib.Path) -> pathlib.Path:
    """A run folder with hand-set seconds: Ours' chain and Dim.I.'s share T(0) (one line,
    10 s); call A (2 threads) tracked Ours, its T(0) and its last iteration (the same model
    as Ours, one cached tracking); call B (an older record: no threads, no stage seconds)
    tracked Dim.I. and replay."""
    (root / "chains").mkdir(parents=True)
    (root / "rows").mkdir()
    t0 = [0, 4, 100, 50, "1.0", "150.0", 10.0]
    for chain, later in (("incremental", [1, 7, 150, 40, "0.9", "160.0", 20.0]),
                         ("no_dim_increment", [1, 4, 150, 40, "0.9", "155.0", 30.0])):
        (root / "chains" / f"{chain}.json").write_text(json.dumps(
            {"iterations": [[chain, *t0], [chain, *later]]}))
    call_a = {"id": "1-a", "rows": ["incremental", "incremental_t0", "incremental_all"],
              "stage_seconds": {"datasets": 7.0, "world_models": 40.0, "tracking": 8.0},
              "threads": 2}
    call_b = {"id": "2-b", "rows": ["no_dim_increment", "replay"], "stage_seconds": {}}
    for row, chain, j, seconds, call in (
            ("incremental", "incremental", 1, 5.0, call_a),
            ("incremental_all", "incremental", 1, 5.0, call_a),
            ("incremental_t0", "incremental", 0, 3.0, call_a),
            ("no_dim_increment", "no_dim_increment", 1, 4.0, call_b),
            ("replay", None, None, 2.0, call_b)):
        entry = {"tracking_seconds": seconds, **({"chain": chain, "selected_iteration": j}
                                                 if chain else {})}
        (root / "rows" / f"{row}.json").write_text(json.dumps({"job": call, "row": entry}))
    return root


def test_seed_cost_counts_shared_models_once_and_threads_as_cores(tmp_path) -> None:
    """By hand: trainings T(0) 10 s x 2 threads = 20, Ours' T(1) 20 x 2 = 40, Dim.I.'s T(1)
    30 x 1 = 30 (chains 90; Ours' chain 60, Dim.I.'s 50); evaluation tracking Ours' T(1)
    5 x 2 once for two rows, T(0) 3 x 2, Dim.I. 4, replay 2 (22); call A's datasets 7 x 2
    = 14 and its world_models 40 x 2 = 80 less its chain's 60 = 20 other; total 146."""
    run = _seed_cost_run(tmp_path / "run")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "seed_cost.py"), str(run),
                          "--against", str(run)],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert result["chains_core_s"] == {"incremental": 60.0, "no_dim_increment": 50.0}
    assert result["rows_core_s"] == {"incremental": 10.0, "incremental_all": 10.0,
                                     "incremental_t0": 6.0, "no_dim_increment": 4.0,
                                     "replay": 2.0}
    assert result["stages_core_s"] == {"datasets": 14.0, "chains": 90.0,
                                       "world_models_other": 20.0, "evaluation_tracking": 22.0}
    assert result["total_core_s"] == 146.0 and result["ratio_total"] == 1.0
    assert result["complete"] is False and result["threads_recorded"] is False



def test_threads_per_job_benchmark_prints_json_last() -> None:
    """One job at 2 threads and two jobs at 1 thread both train (the same tkoop step), and
    the ratio is their rates' quotient."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "threads_per_job.py"),
                          "--steps", "2", "--warmup", "1", "--latent", "40", "--batch", "8"],
                         check=True, capture_output=True, text=True, timeout=300).stdout
    result = json.loads(out.strip().splitlines()[-1])
    one = result["one_job_two_threads_transitions_per_s"]
    two = result["two_jobs_one_thread_transitions_per_s"]
    assert one > 0 and two > 0 and abs(result["ratio"] - two / one) < 1e-12
    assert result["latent_dim"] == 40 and result["batch_slices"] == 8
