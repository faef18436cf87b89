"""Atomic writes: a write that fails or is killed midway leaves the previous file whole."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import signal
import stat
import subprocess
import sys

import matplotlib
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tkoop.atomic import atomic_open, savefig_atomic, write_json_atomic, write_text_atomic  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _leftovers(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_an_exception_midway_keeps_the_previous_file(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "history.csv"
    write_text_atomic(path, "frames,reward\n1,0.5\n")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_open(path, "w", newline="") as handle:
            handle.write("frames,reward\n")
            raise RuntimeError("disk full")
    assert path.read_text() == "frames,reward\n1,0.5\n"
    assert _leftovers(tmp_path) == []


def test_sigkill_midway_keeps_the_previous_file(tmp_path: pathlib.Path) -> None:
    """A process SIGKILLed between two writes of the new content (what a job's time limit did
    to history.csv) leaves the old content at the path; the new one appears nowhere."""
    path = tmp_path / "metadata.json"
    write_json_atomic(path, {"rows": 3})
    child = (f"import os, signal\nfrom tkoop.atomic import atomic_open\n"
             f"with atomic_open({str(path)!r}) as h:\n"
             f"    h.write('{{\"rows\": 4'); h.flush()\n"
             f"    os.kill(os.getpid(), signal.SIGKILL)\n")
    run = subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True)
    assert run.returncode == -signal.SIGKILL, run.stderr.decode()
    assert json.loads(path.read_text()) == {"rows": 3}


def test_writes_replace_the_content_with_the_mode_open_gives(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "sub" / "table.csv"  # the folder is created
    with atomic_open(path, "w", newline="") as handle:
        csv.writer(handle).writerows([["row", "T_sur"], ["incremental", 198.5]])
    with atomic_open(path, "w", newline="") as handle:
        csv.writer(handle).writerows([["row", "T_sur"], ["dkuc", 176.6]])
    assert list(csv.reader(path.open())) == [["row", "T_sur"], ["dkuc", "176.6"]]
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert _leftovers(path.parent) == []


def test_savefig_atomic_writes_a_png(tmp_path: pathlib.Path) -> None:
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    savefig_atomic(fig, tmp_path / "learning_curve.png", dpi=50)
    plt.close(fig)
    assert (tmp_path / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reading_modes_are_refused(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ValueError, match="mode must be 'w' or 'wb'"):
        with atomic_open(tmp_path / "x", "a"):
            pass
