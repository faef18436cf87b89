"""What a reproduction's numbers depend on: the settings recorded next to its models
(``runs/settings.json``) and in its result files (``rows/<row>.json``), so that a run is
resumed, or its rows added to, only with the settings that made it."""

from __future__ import annotations

import contextlib
import fcntl
import json
import pathlib
import subprocess
from collections.abc import Iterator

from omegaconf import DictConfig, OmegaConf

from tkoop.atomic import write_json_atomic
from tkoop.errors import TkoopConfigError
from tkoop.experiment.configs import free_keys

# config keys that do not change any result (marked FREE in the schema): a resumed run may
# differ in these only
FREE_KEYS = free_keys()
# where the shards run never changes a number (tkoop.sharded_tracking); their size does
FREE_SHARD_KEYS = ("workers", "backend", "ray_init_config")


def code_version(root: pathlib.Path = pathlib.Path(__file__).resolve().parents[2]) -> dict:
    """The code a call runs: ``{"commit": HEAD or None (not a git checkout), "code_dirty":
    uncommitted changes under tkoop/, recipes/ or scripts/}``, recorded on each row it
    writes so that the rows older than a fix can be found and rerun."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True,
                                 text=True, check=False, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None
    commit = git("rev-parse", "HEAD")
    dirty = git("status", "--porcelain", "--", "tkoop", "recipes", "scripts")
    return {"commit": commit, "code_dirty": None if commit is None or dirty is None
            else bool(dirty)}


# read when the call starts: a commit made while it runs is not the code it runs
CODE_VERSION = code_version()
UNKNOWN_CODE = {"commit": None, "code_dirty": None}  # made before runs recorded their code


def chain_code(run_dir: pathlib.Path) -> dict:
    """The code that started chain ``run_dir`` (``runs/<chain>/code.json``), which its rows
    are stamped with: a row whose model was resumed from an older run is as old as that
    run, whatever code tracks it. :data:`UNKNOWN_CODE` for runs started before chains
    recorded their code."""
    path = run_dir / "code.json"
    return json.loads(path.read_text()) if path.is_file() else dict(UNKNOWN_CODE)


def stamp_new_chain(run_dir: pathlib.Path, source: pathlib.Path | None = None) -> None:
    """Writes ``code.json`` into a chain's run folder that holds no model or record yet:
    this call's :data:`CODE_VERSION`, or, for a chain that starts from another's T(0)
    (``source``, the ablations' bootstrap), that chain's code."""
    if (run_dir / "code.json").exists() or (run_dir / "state.json").exists() or (
            run_dir / "models").exists():
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / "code.json",
                      chain_code(source) if source is not None else CODE_VERSION)


def settings_changed(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ. A key the saved settings lack is an option added
    after the run was made, whose default is the old behaviour (new options are added
    that way), so it does not count; a saved key that is gone does.

    >>> settings_changed({"train": {"lr": 1e-3}}, {"train": {"lr": 1e-3, "device": "cpu"}})
    []
    >>> settings_changed({"train": {"lr": 1e-3}, "seed": 0}, {"train": {"lr": 2e-3}})
    ['seed', 'train.lr']
    """
    changed = []
    for key in sorted(saved):
        if key not in current:
            changed.append(prefix + key)
        elif isinstance(saved[key], dict) and isinstance(current[key], dict):
            changed += settings_changed(saved[key], current[key], f"{prefix}{key}.")
        elif saved[key] != current[key]:
            changed.append(prefix + key)
    return changed


def result_settings(cfg: DictConfig) -> dict:
    """The config without the keys that change no number (:data:`FREE_KEYS`)."""
    settings = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items()
                if k not in FREE_KEYS}
    shards = settings.pop("tracking_shards", None) or {}
    shards = {k: v for k, v in shards.items() if k not in FREE_SHARD_KEYS}
    if shards.get("references_per_shard") is not None:  # null: one batch, as runs before
        settings["tracking_shards"] = shards
    return settings


def conflicts(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys both settings hold with different values: two result files of one run,
    either of which may predate an option (a key only one holds does not count).

    >>> conflicts({"seed": 0, "train": {"lr": 1e-3}}, {"seed": 0, "train": {"lr": 2e-3, "x": 1}})
    ['train.lr']
    """
    changed = []
    for key in sorted(set(a) & set(b)):
        if isinstance(a[key], dict) and isinstance(b[key], dict):
            changed += conflicts(a[key], b[key], f"{prefix}{key}.")
        elif a[key] != b[key]:
            changed.append(prefix + key)
    return changed


def differences(saved: dict, settings: dict) -> list[str]:
    changed = settings_changed(saved, settings)
    if "tracking_shards" in settings and "tracking_shards" not in saved:
        changed.append("tracking_shards.references_per_shard")
    return changed


def check_settings(cfg: DictConfig, runs: pathlib.Path, write: bool = True) -> None:
    """Refuses to resume ``runs`` with settings that would change its results (a new model
    size or epoch count would otherwise silently reuse the old checkpoints); adding rows
    is allowed. ``write`` false: check only (a reader of a finished run)."""
    settings = result_settings(cfg)
    path = runs / "settings.json"
    if path.is_file():
        changed = differences(json.loads(path.read_text()), settings)
        if changed:
            raise TkoopConfigError(
                f"{runs} was made with other settings ({', '.join(changed)} differ); choose "
                f"another out_dir, or delete {runs} to start over")
    if write:
        write_json_atomic(path, settings)


def finished_rows(out: pathlib.Path, cfg: DictConfig) -> set[str]:
    """The rows whose result file (``out/rows/<row>.json``) exists: their jobs are done and
    are skipped. Refused, before any work, when one was made with other settings (one
    ``out_dir`` holds one run), or when ``out`` holds tables without result files."""
    files = sorted((out / "rows").glob("*.json"))
    if not files and (out / "metrics.json").is_file():
        raise TkoopConfigError(f"{out} holds a metrics.json but no result files (rows/*.json):"
                               f" tables of another layout; choose another out_dir")
    settings, done = result_settings(cfg), set()
    for path in files:
        try:
            saved = json.loads(path.read_text())["settings"]
        except (json.JSONDecodeError, KeyError) as error:
            raise TkoopConfigError(f"{path} is not a result file ({error}); delete it to make "
                                   f"that row again") from error
        changed = differences(saved, settings)
        if changed:
            raise TkoopConfigError(
                f"{path} was made with other settings ({', '.join(changed)} differ); choose "
                f"another out_dir, or delete {out / 'rows'} to start the tables over")
        done.add(path.stem)
    return done


@contextlib.contextmanager
def file_lock(folder: pathlib.Path) -> Iterator[None]:
    """Holds ``folder/.lock`` (``flock``) for jobs of one seed running at once (a hydra
    multirun on the joblib or submitit launcher): they build a datasets folder once, train
    each chain once (an ablation waits for Algorithm 1's T(0)), and remake one
    ``out_dir``'s tables from its result files one after the other."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
