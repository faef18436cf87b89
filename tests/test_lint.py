"""The code passes the project's pinned lint rules (``[tool.ruff.lint]`` in pyproject.toml)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHECKED = ["tkoop", "recipes", "tests", "benchmarks", "examples", "scripts"]


def test_ruff_finds_nothing() -> None:
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", *CHECKED],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert "No module named ruff" not in out.stderr, \
        "ruff is missing: pip install -e '.[test]' (or source scripts/setup_env.sh)"
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
