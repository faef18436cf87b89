"""One heavy job a core at one thread, or one job at two threads: world-model training
throughput of the two ways to use two cores, side by side in one run.

    python benchmarks/threads_per_job.py                 # n 384, the configs' batch of 100
    python benchmarks/threads_per_job.py --steps 20 --latent 64

Each way runs the same tkoop training step (``koopman_train.tkoop_training``: slice replay,
Eq. 6, Adam) on the same synthetic Go2-sized trajectories, each job in a fresh process:
``one_job_two_threads`` is one process at 2 threads; ``two_jobs_one_thread`` two processes
at 1 thread each, started together. Rates are transitions (windows x horizon) per second
over the timed steps after ``--warmup`` untimed ones, summed over the jobs running at once.
``ratio`` = two jobs / one job: above 1, two single-thread jobs (a seed's rows, two seeds)
finish more work on 2 cores than one job given both. Prints JSON last.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

import torch
from koopman_train import synthetic_dataset, tkoop_training


def worker(args: argparse.Namespace) -> None:
    """One job: ``--steps`` timed training steps at ``--threads``; prints its rate."""
    torch.set_num_threads(args.threads)
    ds = synthetic_dataset(tempfile.mkdtemp(), 400, 101)
    _, step = tkoop_training(ds, args.latent, args.batch, args.horizon)
    for _ in range(args.warmup):
        step()
    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    seconds = time.perf_counter() - start
    print(json.dumps({"transitions_per_s": args.steps * args.batch * args.horizon / seconds,
                      "seconds": seconds}))


def run_jobs(args: argparse.Namespace, jobs: int, threads: int) -> float:
    """``jobs`` worker processes at ``threads`` each, started together: their summed rate."""
    command = [sys.executable, __file__, "--worker", "--threads", str(threads),
               *(f"--{k}={getattr(args, k)}" for k in ("latent", "batch", "horizon", "steps",
                                                       "warmup"))]
    procs = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for _ in range(jobs)]
    rates = []
    for proc in procs:
        out, _ = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"a training job failed (exit {proc.returncode})")
        rates.append(json.loads(out.strip().splitlines()[-1])["transitions_per_s"])
    return float(sum(rates))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--latent", type=int, default=384)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--horizon", type=int, default=16)
    parser.add_argument("--steps", type=int, default=60, help="timed steps a job")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="(worker) torch threads")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    one = run_jobs(args, jobs=1, threads=2)
    two = run_jobs(args, jobs=2, threads=1)
    print(json.dumps({"benchmark": "threads_per_job", "latent_dim": args.latent,
                      "batch_slices": args.batch, "horizon": args.horizon, "steps": args.steps,
                      "one_job_two_threads_transitions_per_s": one,
                      "two_jobs_one_thread_transitions_per_s": two, "ratio": two / one}))


if __name__ == "__main__":
    main()
