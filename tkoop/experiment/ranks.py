"""The reproduction under ``torchrun``: its world-model chains spread over the ranks.

    torchrun --standalone --nproc_per_node 4 recipes/reproduce/reproduce.py \\
        --config-name flat-go2-paper train.device=cuda

Rank 0 builds the datasets, trains Algorithm 1's chain (``incremental``) and, once every
rank is done, tracks every row and writes the outputs exactly as one process does; the
other chains (the baselines, then the ablations, which start from Algorithm 1's T(0) and
so wait for it; with ``algorithm.stop_at_convergence``, the paper-scale setting, an ablation
runs as many iterations as Algorithm 1 and so waits for its whole chain) are shared out over
all ranks by :func:`assign_chains`. Each rank trains
its models alone on its own device (``cuda:LOCAL_RANK`` for ``train.device`` cuda or auto;
:func:`tkoop.training.separate_models_per_rank`); the process group (gloo, also on GPU
machines: it only carries barriers) makes the ranks wait for each other. The ranks share the
runs directory (one machine, or a shared filesystem). A chain trains the same model on any
rank (seeded per chain), and a later call on one process finds every model and continues.
"""

from __future__ import annotations

import datetime
import math
import os
import time
from collections.abc import Callable

import torch

from tkoop.errors import TkoopConfigError
from tkoop.training import resolve_device

BARRIER_TIMEOUT = datetime.timedelta(days=30)  # a rank may wait for whole chains (torchrun
# ends every rank when one fails, so a dead rank does not leave the others waiting)


def start_ranks(device: str) -> tuple[int, int]:
    """(rank, world size): (0, 1) without ``torchrun``; else joins the process group and
    puts this rank on its GPU (``cuda:LOCAL_RANK``) when ``device`` resolves to CUDA."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1
    import torch.distributed as dist

    resolved = resolve_device(device)
    if resolved.type == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        if resolved.index is not None or local >= torch.cuda.device_count():
            raise TkoopConfigError(
                f"under torchrun each rank takes cuda:LOCAL_RANK: use train.device=cuda or "
                f"auto (not {device!r}) and at most {torch.cuda.device_count()} processes "
                f"per node (LOCAL_RANK {local})")
        torch.cuda.set_device(local)
    dist.init_process_group("gloo", timeout=BARRIER_TIMEOUT)
    return dist.get_rank(), dist.get_world_size()


def wait_for_ranks() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def stop_ranks() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def assign_chains(chains: list[str], world: int, cost: Callable[[str], int],
                  waits: Callable[[str], bool]) -> list[list[str]]:
    """The chains each rank trains, in order: ``incremental`` first on rank 0, the others
    greedily to the least loaded rank, largest ``cost`` (models to train) first; within a
    rank the chains that ``waits`` for Algorithm 1's T(0) come last.

    >>> cost = {"incremental": 3, "no_dim_increment": 2, "dkuc": 1, "nndm": 1}.get
    >>> assign_chains(["incremental", "no_dim_increment", "dkuc", "nndm"], 2, cost,
    ...               lambda c: c.startswith("no_"))
    [['incremental', 'nndm'], ['dkuc', 'no_dim_increment']]
    >>> assign_chains(["incremental", "dkuc"], 1, cost, lambda c: False)
    [['incremental', 'dkuc']]
    """
    ranks: list[list[str]] = [[] for _ in range(world)]
    load = [0] * world
    if "incremental" in chains:
        ranks[0].append("incremental")
        load[0] = cost("incremental")
    rest = sorted((c for c in chains if c != "incremental"), key=lambda c: (-cost(c),
                                                                             chains.index(c)))
    for chain in rest:
        rank = min(range(world), key=lambda r: (load[r], r))
        ranks[rank].append(chain)
        load[rank] += cost(chain)
    return [sorted(r, key=lambda c: (c != "incremental", waits(c), chains.index(c)))
            for r in ranks]


def wait_until(ready: Callable[[], bool], what: str, poll_s: float = 5.0,
               timeout_s: float | None = None) -> None:
    """Polls ``ready()`` (e.g. Algorithm 1's ``state.json`` holds T(0)) until it holds
    (``timeout_s`` None: as long as it takes)."""
    deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
    while not ready():
        if time.monotonic() > deadline:
            raise TimeoutError(f"waited {timeout_s:.0f} s for {what}; is rank 0 still running?")
        time.sleep(poll_s)
