"""One-off: re-saves the project's committed checkpoints as plain data, so that
:func:`tkoop.rl.load_checkpoint` (``torch.load(weights_only=True)``) reads every one of them.

    python lab/resave_checkpoints.py            # every *.pt tracked by git
    python lab/resave_checkpoints.py FILE...    # only these (your own files, see below)

Each file is read here with ``torch.load(weights_only=False)`` ONLY because it is this
project's own committed file, written by its own code (its history is in git): that unpickler
runs whatever code a pickle names, so it must never be used on a file from anywhere else.

Per file: its objects that torch's restricted unpickler refuses become plain data (a
TensorDict as :func:`tkoop.rl.tensordict_to_plain`, which the readers rebuild; a numpy array
as a tensor of the same dtype and bits; a numpy scalar as a Python number); the file is
re-saved atomically with :func:`tkoop.rl.save_checkpoint` (the envelope it already has) and
read back with ``weights_only=True``; the sha256 of every tensor's bytes, keyed by its path
in the nested structure, must be the same before and after, and so must every other value.
A file that already reads under ``weights_only=True`` is left byte for byte as it is (its
sha256 is what the dataset metadata and the policy READMEs cite). For each walking policy
the actor's deterministic actions on a fixed observation batch are computed before anything
is re-saved (kept in ``lab/resave_reference_actions.pt``) and compared, exactly, with those of
the actor :func:`tkoop.rl.ppo.load_walking_policy` gives afterwards.

Prints one JSON line per file and writes them all to ``lab/resave_checkpoints.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tkoop.atomic import atomic_open, write_json_atomic
from tkoop.policies import make_walking_actor_critic
from tkoop.rl import load_checkpoint, save_checkpoint, tensordict_from_plain, tensordict_to_plain
from tkoop.rl.checkpoint import _FORMAT, plain_violation
from tkoop.rl.ppo import load_walking_policy, make_env, policy_joints

ROOT = pathlib.Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "lab" / "resave_reference_actions.pt"
REPORT = ROOT / "lab" / "resave_checkpoints.json"
OBSERVATIONS = 64  # robots in the fixed observation batch of the action check


def tracked_checkpoints() -> list[pathlib.Path]:
    names = subprocess.run(["git", "ls-files", "*.pt"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split()
    return [ROOT / name for name in names]


def read_own_file(path: pathlib.Path) -> Any:
    """The whole pickle, classes included: for this project's committed files only."""
    return torch.load(path, map_location="cpu", weights_only=False)


def to_plain(value: Any) -> tuple[Any, list[str]]:
    """(``value`` as plain data, what was converted where); containers with nothing to convert
    are returned as they are (a state dict keeps its ``_metadata``)."""
    converted: list[str] = []

    def walk(x: Any, where: str) -> Any:
        if isinstance(x, TensorDictBase):
            converted.append(f"{where}: {type(x).__name__} -> tensordict_to_plain")
            return tensordict_to_plain(x)
        if isinstance(x, np.ndarray):
            converted.append(f"{where}: numpy.ndarray {x.dtype} -> tensor")
            return torch.from_numpy(np.ascontiguousarray(x).copy())
        if isinstance(x, np.generic):
            converted.append(f"{where}: {type(x).__name__} -> {type(x.item()).__name__}")
            return x.item()
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            converted.append(f"{where}: {type(x).__name__} -> dict")
            return walk(dataclasses.asdict(x), where)
        if isinstance(x, dict):
            items = {k: walk(v, f"{where}/{k}") for k, v in x.items()}
            if all(items[k] is v for k, v in x.items()):
                return x
            out = type(x)(items)
            if hasattr(x, "_metadata"):
                out._metadata = x._metadata
            return out
        if type(x) in (list, tuple):
            items = [walk(v, f"{where}/{i}") for i, v in enumerate(x)]
            if all(a is b for a, b in zip(items, x)):
                return x
            return type(x)(items)
        return x

    return walk(value, ""), converted


def _shown(path: pathlib.Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _tensor_sha256(t: torch.Tensor) -> str:
    t = t.detach().cpu().contiguous()
    digest = hashlib.sha256(f"{t.dtype}|{tuple(t.shape)}|".encode())
    digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def fingerprint(value: Any) -> tuple[dict[str, str], dict[str, str]]:
    """({path: sha256 of the tensor there}, {path: repr of the other leaves}); a TensorDict
    and a numpy array are keyed as their plain form is, so before and after compare."""
    tensors: dict[str, str] = {}
    others: dict[str, str] = {}

    def walk(x: Any, where: str) -> None:
        if isinstance(x, TensorDictBase):
            walk(tensordict_to_plain(x), where)
        elif isinstance(x, torch.Tensor):
            tensors[where] = _tensor_sha256(x)
        elif isinstance(x, np.ndarray):
            tensors[where] = _tensor_sha256(torch.from_numpy(np.ascontiguousarray(x)))
        elif isinstance(x, np.generic):
            others[where] = repr(x.item())
        elif isinstance(x, dict):
            for k, v in x.items():
                walk(v, f"{where}/{k}")
        elif type(x) in (list, tuple):
            others[f"{where}#"] = f"{type(x).__name__}[{len(x)}]"
            for i, v in enumerate(x):
                walk(v, f"{where}/{i}")
        else:
            others[where] = repr(x)

    walk(value, "")
    return tensors, others


def _actions(actor: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return actor(TensorDict(observation=obs, batch_size=[obs.shape[0]]))["action"].clone()


def _observations(obs_dim: int) -> torch.Tensor:
    return torch.randn(OBSERVATIONS, obs_dim, generator=torch.Generator().manual_seed(0))


def reference_actions(path: pathlib.Path, blob: Any) -> torch.Tensor | None:
    """The deterministic actions of a walking policy as it was before (the actor built the
    way :func:`load_walking_policy` builds it, from the file read in full); None: no policy."""
    payload = blob.get("payload") if isinstance(blob, dict) else None
    if not isinstance(payload, dict) or "actor" not in payload or "config" not in payload:
        return None
    cfg = payload["config"]
    actor, _, _ = make_walking_actor_critic(
        payload["obs_dim"], payload["default_pose"], action_scale=cfg["policy"]["action_scale"],
        hidden=cfg["policy"]["hidden"], init_std=cfg["policy"]["init_std"],
        controlled=policy_joints(cfg))
    actor.load_state_dict(payload["actor"])
    return _actions(actor.eval(), _observations(payload["obs_dim"]))


def resume_state_identical(path: pathlib.Path, before: Any) -> bool | None:
    """For a PPO training checkpoint (``last.pt``): whether the state a resume takes from the
    re-saved file (``recipes/ppo/train.py``'s readers) is the one the file held before: the
    collector's carried TensorDict rebuilt, and the env's simulation state loaded into a
    fresh env of the run's config and read back; None: not a training checkpoint."""
    old = before.get("payload") if isinstance(before, dict) else None
    if not isinstance(old, dict) or "carrier" not in old or "env" not in old:
        return None
    sys.path.insert(0, str(ROOT / "recipes" / "ppo"))
    from train import simulation_state_from_plain

    new = load_checkpoint(path)
    carrier, old_carrier = tensordict_from_plain(new["carrier"]), old["carrier"]
    if not isinstance(old_carrier, TensorDictBase):  # a file re-saved before
        old_carrier = tensordict_from_plain(old_carrier)
    if carrier.batch_size != old_carrier.batch_size or \
            fingerprint(carrier) != fingerprint(old_carrier):
        return False
    env = make_env(new["config"]["env"], num_envs=int(old["env"]["phys"].shape[0]))
    try:
        env.load_simulation_state(simulation_state_from_plain(new["env"]))
        state = env.simulation_state()
    finally:
        env.close()
    return fingerprint(state) == fingerprint(old["env"])


def resave(path: pathlib.Path) -> dict[str, Any]:
    """Re-saves one file as plain data (if it is not already) and checks it."""
    blob = read_own_file(path)
    before = fingerprint(blob)
    size_before = path.stat().st_size
    plain, converted = to_plain(blob)
    try:
        torch.load(path, map_location="cpu", weights_only=True)
        already_plain = True
    except Exception:
        already_plain = False
    enveloped = isinstance(plain, dict) and plain.get("format") == _FORMAT
    if not already_plain:
        if enveloped:
            save_checkpoint(path, plain["payload"])
        else:  # not the project's envelope: the same layout, written as save_checkpoint does
            found = plain_violation(plain)
            if found:
                raise SystemExit(f"{path}: cannot make {found} plain")
            with atomic_open(path, "wb") as handle:
                torch.save(plain, handle)
    after_blob = ({"format": _FORMAT, "payload": load_checkpoint(path)} if enveloped
                  else torch.load(path, map_location="cpu", weights_only=True))
    after = fingerprint(after_blob)
    return {"file": _shown(path), "tensors": len(before[0]),
            "sha256_before_equals_after": before[0] == after[0],
            "other_values_equal": before[1] == after[1],
            "bytes_before": size_before, "bytes_after": path.stat().st_size,
            "rewritten": not already_plain, "converted": converted,
            **({} if (resumed := resume_state_identical(path, blob)) is None
               else {"resume_state_identical": resumed})}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=pathlib.Path,
                        help="checkpoints to re-save (default: every *.pt tracked by git)")
    args = parser.parse_args(argv)
    files = [p.resolve() for p in args.files] or tracked_checkpoints()
    torch.set_num_threads(1)
    # first, before any file changes: each walking policy's actions, read as it is now
    references = {}
    for path in files:
        actions = reference_actions(path, read_own_file(path))
        if actions is not None:
            references[_shown(path)] = actions
    with atomic_open(REFERENCE, "wb") as handle:
        torch.save(references, handle)
    references = torch.load(REFERENCE, weights_only=True)
    rows, ok = [], True
    for path in files:
        row = resave(path)
        name = row["file"]
        if name in references:  # now through the library's own (weights-only) reader
            actor, blob = load_walking_policy(str(path))
            row["policy_actions_identical"] = bool(torch.equal(
                _actions(actor, _observations(blob["obs_dim"])), references[name]))
        ok &= row["sha256_before_equals_after"] and row["other_values_equal"] \
            and row.get("policy_actions_identical", True) \
            and row.get("resume_state_identical", True)
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json_atomic(REPORT, {"all_equal": ok, "files": rows})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
