"""tkoop.experiment.suite_readme: a suite's generated README from hand-made metrics.json files
whose cells are known, and from the committed Flat-Go2 CPU folder."""

from __future__ import annotations

import json
import pathlib
import statistics

import pytest
from markdown_tables import flat_md

from tkoop.experiment.suite_readme import suite_readme, write_suite_readme

REPO = pathlib.Path(__file__).resolve().parents[1]


def _plain(t_sur: float, ci: list[float], or_fall: float, fell: float, e_jrpe: float,
           e_roe: float) -> dict:
    return {"T_sur": t_sur, "T_sur_ci": ci, "T_sur_or_fall": or_fall,
            "T_sur_or_fall_ci": [or_fall - 3.0, or_fall + 2.0], "fall_share": fell,
            "E_JrPE": e_jrpe, "E_ROE": e_roe, "E_JrAE": 40.0, "E_RPE": 0.1}


def _write(folder: pathlib.Path, seed: int, rows: dict[str, tuple[str, dict]]) -> None:
    metrics = {"suite": "flat-go2", "scale": "cpu", "seed": seed, "robot": "go2",
               "terrain": "flat", "eps_fail": 0.16, "eval_references": 8,
               "rows": {r: {"label": label, "tracking": {"0.0": m, "1.0": m}}
                        for r, (label, m) in rows.items()}, "chains": {}}
    (folder / f"seed{seed}").mkdir(parents=True)
    (folder / f"seed{seed}" / "metrics.json").write_text(json.dumps(metrics))


def _cells(text: str, label: str) -> list[str]:
    line = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_one_seed_shows_the_intervals_and_the_paper(tmp_path) -> None:
    folder = tmp_path / "results" / "flat-go2" / "cpu"
    _write(folder, 0, {"incremental": ("Ours", _plain(150.3, [140.1, 160.4], 120.7, 0.375,
                                                      0.0213, 0.0321)),
                       "replay": ("replay", _plain(180.6, [170.2, 190.8], 175.4, 0.0625,
                                                   0.0302, 0.0582))})
    (folder / "seed0" / "table.md").write_text("t")
    (folder / "seed0" / "tracking.mp4").write_bytes(b"")
    (folder / "why.md").write_text("why")
    notebook = tmp_path / "lab" / "results" / "flat-go2" / "cpu" / "NOTEBOOK.md"
    notebook.parent.mkdir(parents=True)
    notebook.write_text("history")
    text = flat_md(suite_readme(folder))
    assert text.startswith("# flat-go2, cpu scale: seed 0\n")
    assert "`python recipes/reproduce/summarize.py results/flat-go2/cpu`" in text
    assert "python recipes/reproduce/reproduce.py --config-name flat-go2 seed=0" in text
    assert _cells(text, "Ours") == ["Ours", "150.3 [140.1, 160.4]", "120.7 [117.7, 122.7]",
                                    "38%", "0.0213", "0.0321", "185.6"]
    assert _cells(text, "replay") == ["replay", "180.6 [170.2, 190.8]",
                                      "175.4 [172.4, 177.4]", "6%", "0.0302", "0.0582", ""]
    assert ("- `seed0/`: [metrics.json](seed0/metrics.json), [table.md](seed0/table.md), "
            "[tracking.mp4](seed0/tracking.mp4)") in text
    assert "[why.md](why.md)" in text
    assert "(../../../lab/results/flat-go2/cpu/NOTEBOOK.md)" in text
    path = write_suite_readme(folder)
    assert path == folder / "README.md" and flat_md(path.read_text()) == text
    assert flat_md(suite_readme(folder)) == text  # its own README is not listed among the files


def test_two_seeds_show_mean_and_sd(tmp_path) -> None:
    folder = tmp_path / "results" / "flat-go2" / "cpu"
    _write(folder, 0, {"incremental": ("Ours", _plain(180.0, [175.0, 185.0], 170.0, 0.1,
                                                      0.02, 0.01))})
    _write(folder, 1, {"incremental": ("Ours", _plain(190.0, [185.0, 195.0], 180.0, 0.2,
                                                      0.03, 0.03)),
                       "dkuc": ("DKUC", _plain(120.0, [110.0, 130.0], 100.0, 0.5, 0.1, 0.2))})
    text = flat_md(suite_readme(folder))
    assert text.startswith("# flat-go2, cpu scale: seeds 0, 1\n")
    # sd of (180, 190) = sqrt(2 * 5^2 / 1) = 7.07; falls 10 % and 20 %: 15 %
    assert _cells(text, "Ours") == ["Ours", "185.0 ± 7.1", "175.0 ± 7.1", "15%", "0.0250",
                                    "0.0200", "185.6"]
    # in seed 1 only: that seed's intervals, and the label says which seed
    assert _cells(text, "DKUC (seed 1)") == ["DKUC (seed 1)", "120.0 [110.0, 130.0]",
                                             "100.0 [97.0, 102.0]", "50%", "0.1000",
                                             "0.2000", "115.7"]
    assert "seed=1" in text and "why.md" not in text and "NOTEBOOK" not in text


def test_no_metrics_is_an_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        suite_readme(tmp_path)


def test_committed_flat_go2_readme_is_short_and_shows_ours() -> None:
    folder = REPO / "results" / "flat-go2" / "cpu"
    runs = [json.loads(p.read_text()) for p in sorted(folder.glob("seed*/metrics.json"))]
    if not runs:
        pytest.skip("no committed Flat-Go2 CPU metrics")
    text = flat_md(suite_readme(folder))
    ours = [r["rows"]["incremental"]["tracking"]["0.0"] for r in runs]
    t = [m["T_sur"] for m in ours]
    cell = (f"{statistics.mean(t):.1f} ± {statistics.stdev(t):.1f}" if len(t) > 1 else
            f"{t[0]:.1f} [{ours[0]['T_sur_ci'][0]:.1f}, {ours[0]['T_sur_ci'][1]:.1f}]")
    assert len(text.splitlines()) < 60
    assert _cells(text, "Ours")[1] == cell
