"""One process against two on this machine: Koopman training and legged-env collection.

    python benchmarks/scaling.py                      # defaults: Go2-sized model, 512 robots
    python benchmarks/scaling.py --steps 20 --robots 64 --sim-steps 20   # quick

Training: the same KoopmanModel (n' = 35, m = 12, ResNet 256 x 3, n = 384) and global
minibatch (``--batch`` windows of H + 1 = 17 steps) trained by one process with 2 torch
threads, then by two processes (torch.distributed, gloo) with 1 thread each, each on half of
every minibatch (tkoop.training); rate = windows per second of wall time, after a warm-up.
Collection: ``--robots`` Go2 robots stepped with random joint targets by one LeggedEnv with 2
physics threads, then by two processes with half the robots and 1 thread each; rate =
robot control steps per second. Walking-policy collection
(:func:`tkoop.data.parallel.collect_sharded`, the Flat-Go2 policy): ``--shards`` shards of
``--shard-robots`` robots for ``--length`` steps by one process (TorchRL ``Collector``), then
by two worker processes (``MultiSyncCollector``), worker start-up included; rate = robot
steps per second. The last line is JSON with the rates per setting and the ratios (two
processes / one).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import tempfile
import time

import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _train_rate(data: str, steps: int, batch: int, warmup: int) -> float:
    from tkoop.data import TrajectoryDataset
    from tkoop.models import KoopmanModel
    from tkoop.objectives import KoopmanKStepLoss
    from tkoop.training import TrainConfig, train_world_model

    ds = TrajectoryDataset.load(data)
    cfg = TrainConfig(epochs=1, batch_size=batch, minibatches_per_epoch=warmup, seed=0)
    make = lambda: KoopmanModel(35, 12, 384, hidden=256, blocks=3)  # noqa: E731
    train_world_model(make, KoopmanKStepLoss, ds, 16, cfg, progress=False)  # warm-up
    cfg = TrainConfig(epochs=1, batch_size=batch, minibatches_per_epoch=steps, seed=0)
    start = time.perf_counter()
    train_world_model(make, KoopmanKStepLoss, ds, 16, cfg, progress=False)
    return steps * batch / (time.perf_counter() - start)


def _sim_rate(robots: int, steps: int, threads: int) -> float:
    from tkoop.envs import LeggedEnv

    env = LeggedEnv("go2", num_envs=robots, seed=0, num_threads=threads)
    td = env.reset()
    low, high = torch.as_tensor(env.robot.u_min), torch.as_tensor(env.robot.u_max)
    g = torch.Generator().manual_seed(0)
    actions = [low + (high - low) * torch.rand(robots, low.numel(), generator=g)
               for _ in range(steps)]
    env.step(td.set("action", actions[0].float()))  # warm-up
    start = time.perf_counter()
    for action in actions:
        td = env.step(td.set("action", action.float()))["next"]
    env.close()
    return robots * steps / (time.perf_counter() - start)


def _collect_rate(shards: int, robots: int, length: int, workers: int) -> float:
    from tkoop.data.parallel import collect_sharded
    from tkoop.rl.ppo import load_walking_policy

    policy = pathlib.Path(__file__).resolve().parents[1] / "checkpoints/ppo/flat-go2/policy.pt"
    actor, blob = load_walking_policy(str(policy))
    start = time.perf_counter()
    # a walking policy barely falls: asking for 90 % of the robots runs all the shards
    collect_sharded(blob["config"]["env"], actor, int(0.9 * shards * robots), length, seed=0,
                    robots_per_shard=robots, workers=workers,
                    backend="direct" if workers == 1 else "process", progress=False)
    return shards * robots * (length + 1) / (time.perf_counter() - start)


def _tracking_setup(refs: int, steps: int):
    """``refs`` walking-policy references and a Go2-sized KoopmanModel (n = 384, ResNet
    256 x 3, random lift, (A, B) fit by least squares on the references): the MPC's cost
    per step is that of a trained model of this size."""
    from tkoop.data.collect import add_reference_noise
    from tkoop.data.parallel import collect_sharded
    from tkoop.models import KoopmanModel
    from tkoop.models.least_squares import refit_linear_operators
    from tkoop.rl.ppo import load_walking_policy

    policy = pathlib.Path(__file__).resolve().parents[1] / "checkpoints/ppo/flat-go2/policy.pt"
    actor, blob = load_walking_policy(str(policy))
    length = 20 + steps + 17
    rows = collect_sharded(blob["config"]["env"], actor, refs, length, seed=1,
                           robots_per_shard=refs + refs // 4, workers=1, backend="direct",
                           exploration="deterministic", progress=False)
    rows.set("state_noisy", add_reference_noise(rows["state"], 0.05, seed=7))
    x, u = rows["state"], rows["action"]
    torch.manual_seed(0)
    model = KoopmanModel(35, 12, 384, hidden=256, blocks=3, state_mean=x.reshape(-1, 35).mean(0),
                         state_std=x.reshape(-1, 35).std(0).clamp_min(1e-3))
    model = refit_linear_operators(model, x[:, :-1].reshape(-1, 35), u[:, :-1].reshape(-1, 12),
                                   x[:, 1:].reshape(-1, 35)).eval()
    return rows, model


def _track_rate(rows, model, steps: int, workers: int) -> float:
    """Robot control steps per second of an MPC tracking ``rows`` (push 1 m/s): one batch in
    this process, or shards of half the references on ``workers`` spawned processes at one
    thread each (``tkoop.sharded_tracking``, pool start-up included)."""
    from tkoop.sharded_tracking import ControllerSpec, ShardConfig, track_sharded
    from tkoop.tracking import TrackingConfig, make_tracking_env, track

    cfg = TrackingConfig(steps=steps, push_velocity=1.0)
    spec = ControllerSpec(method="incremental", model=model, horizon=16, Q=1.0, R=1e-3)
    n = rows.batch_size[0]
    start = time.perf_counter()
    if workers == 1:
        env = make_tracking_env("go2", n, steps=steps)
        track(env, spec.build(env, 0), rows, cfg, eps_fail=0.16, progress=False)
        env.close()
    else:
        track_sharded("go2", "flat", 0, spec, rows, cfg, 0.16,
                      ShardConfig(references_per_shard=-(-n // workers), workers=workers,
                                  backend="process"), progress=False)
    return n * steps / (time.perf_counter() - start)


def _worker(rank: int, world: int, kind: str, args: dict, init: str, out: str) -> None:
    torch.set_num_threads(1)
    if kind == "train":
        dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
        try:
            rate = _train_rate(args["data"], args["steps"], args["batch"], args["warmup"])
        finally:
            dist.destroy_process_group()
    else:
        dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
        dist.barrier()  # both start stepping together
        rate = _sim_rate(args["robots"] // world, args["sim_steps"], 1)
        dist.destroy_process_group()
    pathlib.Path(f"{out}.{rank}").write_text(json.dumps(rate))


def _two(kind: str, args: dict, tmp: pathlib.Path) -> float:
    """The rate of two processes together (training: windows of the global batch per
    second, the slower rank; collection: the sum of both ranks' robot steps per second)."""
    init = f"file://{tmp / f'rendezvous-{kind}'}"
    mp.spawn(_worker, args=(2, kind, args, init, str(tmp / kind)), nprocs=2)
    rates = [json.loads((tmp / f"{kind}.{r}").read_text()) for r in range(2)]
    return min(rates) if kind == "train" else sum(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="training minibatches")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--batch", type=int, default=100, help="global minibatch (windows)")
    parser.add_argument("--robots", type=int, default=512)
    parser.add_argument("--sim-steps", type=int, default=100)
    parser.add_argument("--shards", type=int, default=4, help="collection shards")
    parser.add_argument("--shard-robots", type=int, default=256)
    parser.add_argument("--length", type=int, default=100, help="collected trajectory steps")
    parser.add_argument("--track-refs", type=int, default=256, help="tracked references")
    parser.add_argument("--track-steps", type=int, default=50)
    args = vars(parser.parse_args())
    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")
    from koopman_train import synthetic_dataset  # the same synthetic trajectories

    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = pathlib.Path(tmp_name)
        synthetic_dataset(str(tmp / "data"), trajectories=256, length=101)
        args["data"] = str(tmp / "data")
        torch.set_num_threads(2)
        train_one = _train_rate(args["data"], args["steps"], args["batch"], args["warmup"])
        train_two = _two("train", args, tmp)
        sim_one = _sim_rate(args["robots"], args["sim_steps"], 2)
        sim_two = _two("sim", args, tmp)
        collect_one = _collect_rate(args["shards"], args["shard_robots"], args["length"], 1)
        torch.set_num_threads(1)  # the main process only gathers; each worker steps one core
        collect_two = _collect_rate(args["shards"], args["shard_robots"], args["length"], 2)
        torch.set_num_threads(2)
        rows, model = _tracking_setup(args["track_refs"], args["track_steps"])
        track_one = _track_rate(rows, model, args["track_steps"], 1)
        torch.set_num_threads(1)
        track_two = _track_rate(rows, model, args["track_steps"], 2)
    result = {"benchmark": "scaling", "cores": os.cpu_count(),
              "train_windows_per_s": {"1 process x 2 threads": round(train_one, 1),
                                      "2 processes x 1 thread": round(train_two, 1)},
              "train_ratio": round(train_two / train_one, 3),
              "sim_robot_steps_per_s": {"1 process x 2 threads": round(sim_one, 1),
                                        "2 processes x 1 thread": round(sim_two, 1)},
              "sim_ratio": round(sim_two / sim_one, 3),
              "collect_robot_steps_per_s": {"1 process x 2 threads": round(collect_one, 1),
                                            "2 worker processes": round(collect_two, 1)},
              "collect_ratio": round(collect_two / collect_one, 3),
              "track_robot_steps_per_s": {"1 process x 2 threads": round(track_one, 1),
                                          "2 worker processes": round(track_two, 1)},
              "track_ratio": round(track_two / track_one, 3),
              "args": {k: v for k, v in args.items() if k != "data"}}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
