"""The code passes the project's lint: the hooks of ``.pre-commit-config.yaml`` (ruff with the
pinned rules of ``[tool.ruff.lint]`` in pyproject.toml, no unsafe checkpoint loading, no
trailing whitespace) on every tracked file, as ``pre-commit run --all-files`` runs them."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_pre_commit_hooks_pass_on_every_file(tmp_path) -> None:
    if not (ROOT / ".git").exists():  # pre-commit reads the files git tracks
        import pytest

        pytest.skip("not a git checkout")
    # the hooks' ``python`` is this interpreter; pre-commit keeps its cache in tmp_path
    env = {**os.environ, "PRE_COMMIT_HOME": str(tmp_path / "cache"),
           "PATH": f"{pathlib.Path(sys.executable).parent}:{os.environ.get('PATH', '')}"}
    out = subprocess.run([sys.executable, "-m", "pre_commit", "run", "--all-files",
                          "--show-diff-on-failure"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600, check=False, env=env)
    assert "No module named pre_commit" not in out.stderr, \
        "pre-commit is missing: pip install -e '.[test]' (or source scripts/setup_env.sh)"
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
