"""A reproduction records the code that made each row: the commit it runs, whether the code is
dirty, and each chain's stamp (:mod:`tkoop.experiment.settings`)."""

from __future__ import annotations

import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _git(repo: pathlib.Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t",
                           *args], capture_output=True, text=True, check=True).stdout.strip()


def _history(repo: pathlib.Path, commits: int) -> list[str]:
    """A repository of ``commits`` commits, oldest first."""
    repo.mkdir()
    _git(repo, "init", "-q")
    shas = []
    for k in range(commits):
        (repo / "f").write_text(str(k))
        _git(repo, "add", "f")
        _git(repo, "commit", "-q", "-m", str(k))
        shas.append(_git(repo, "rev-parse", "HEAD"))
    return shas


def test_a_reproduction_records_the_commit_it_runs_and_whether_its_code_is_dirty(
        tmp_path) -> None:
    from tkoop.experiment.settings import code_version

    assert code_version(tmp_path) == {"commit": None, "code_dirty": None}  # not a checkout
    (sha,) = _history(tmp_path / "repo", 1)
    assert code_version(tmp_path / "repo") == {"commit": sha, "code_dirty": False}
    (tmp_path / "repo" / "tkoop").mkdir()
    (tmp_path / "repo" / "tkoop" / "x.py").write_text("")  # untracked code counts
    assert code_version(tmp_path / "repo") == {"commit": sha, "code_dirty": True}


def test_a_chain_is_stamped_with_the_code_that_started_it(tmp_path) -> None:
    """A row's commit is its chain's (``runs/<chain>/code.json``): a chain resumed from a run
    made before runs recorded their code stays unknown, whatever code resumes it."""
    from tkoop.experiment.settings import CODE_VERSION, UNKNOWN_CODE, chain_code, stamp_new_chain

    fresh, old, ablation = (tmp_path / n for n in ("dkrl", "dkuc", "no_dim_increment"))
    stamp_new_chain(fresh)
    assert chain_code(fresh) == CODE_VERSION
    (old / "models").mkdir(parents=True)  # an older run, resumed
    stamp_new_chain(old)
    assert chain_code(old) == UNKNOWN_CODE and not (old / "code.json").exists()
    stamp_new_chain(ablation, source=old)  # starts from another chain's T(0)
    assert chain_code(ablation) == UNKNOWN_CODE and (ablation / "code.json").is_file()
