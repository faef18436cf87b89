"""tkoop.experiment.summary: the summary over seeds and Table 1 over suites, from
hand-made metrics.json files whose means and spreads are known."""

from __future__ import annotations

import json
import pathlib

import pytest
from markdown_tables import flat_md

from tkoop.experiment.compare import main as compare_main
from tkoop.experiment.summary import PAPER, summarize, summarize_suites


def _metrics(suite: str, seed: int, t_sur: dict[str, float], falls: bool = True) -> dict:
    rows = {}
    for row, t in t_sur.items():
        m = {"T_sur": t, "T_sur_ci": [t - 2, t + 1], "E_JrPE": t / 4000,
             "E_JrPE_ci": [t / 4000 - 1e-3, t / 4000 + 1e-3], "E_JrAE": 50.0,
             "E_RPE": 0.1, "E_ROE": 0.04}
        if falls:  # two steps lost to falls, none of the robots down at the end
            m.update(T_sur_or_fall=t - 2, fall_share=0.0, fall_share_ci=[0.0, 0.3])
        rows[row] = {"label": row, "tracking": {"0.0": m}}
    return {"suite": suite, "scale": "cpu", "seed": seed, "eval_references": 8,
            "eps_fail": 0.16, "rows": rows, "chains": {}}


def _write(root: pathlib.Path, suite: str, seed: int, t_sur: dict[str, float],
           falls: bool = True) -> None:
    folder = root / suite / "cpu" / f"seed{seed}"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(_metrics(suite, seed, t_sur, falls)))


def test_table_1_over_suites_and_the_summary_over_seeds(tmp_path) -> None:
    _write(tmp_path, "flat-go2", 0, {"incremental": 190.0, "dkuc": 150.0})
    _write(tmp_path, "flat-go2", 1, {"incremental": 194.0, "dkuc": 140.0})
    _write(tmp_path, "flat-a1", 0, {"incremental": 180.0})
    text = flat_md(summarize_suites(tmp_path))
    ours = next(line for line in text.splitlines() if line.startswith("| Ours"))
    cells = [c.strip() for c in ours.strip("|").split("|")]
    # suites in name order: flat-a1 (one seed: its interval), flat-go2 (two: mean ± sd)
    assert cells[1] == "180.0 [178.0, 181.0] (191.4)"
    assert cells[2] == "192.0 ± 2.8 (185.6)"  # sd of 190, 194 = 2.83
    assert cells[3] == "186.0 (188.5)"  # (180 + 192) / 2; paper (191.37 + 185.58) / 2
    dkuc = next(line for line in text.splitlines() if line.startswith("| DKUC"))
    assert [c.strip() for c in dkuc.strip("|").split("|")][1:4] == [
        "", "145.0 ± 7.1 (115.7)", "145.0 (115.7) over 1 of 2 suites"]
    assert (tmp_path / "summary.csv").is_file()
    # each suite's targets follow the table, with the suite's why.md where there is one
    assert "### flat-go2: targets (plain protocol, mean over seeds 0, 1)" in text
    assert ("192.0 against 185.6: met by the paper's T_sur; 190.0 counting falls: met; target "
            "**met**") in text and "Pairs in the paper's order: 1 of 1" in text
    assert ("180.0 against 191.4: not met, 1.4 steps short of 181.4 by the paper's T_sur; "
            "178.0 counting falls: not met, 3.4 steps short of 181.4; target **not met**") in text
    (tmp_path / "flat-a1" / "cpu" / "why.md").write_text("Flat-A1 is short because X.\n")
    text = flat_md(summarize_suites(tmp_path))
    assert text.index("short of 181.4") < text.index("Flat-A1 is short because X.") < text.index(
        "### flat-go2")
    per_seed = summarize(tmp_path / "flat-go2" / "cpu")
    line = next(row for row in per_seed.splitlines() if row.startswith("| incremental"))
    assert "190.0 [188.0, 191.0]" in line and "192.0 ± 2.8" in line and "185.6" in line
    with pytest.raises(SystemExit, match="no <suite>/cpu"):
        summarize_suites(tmp_path / "empty")


def test_targets_name_ours_distance_and_each_reversed_pair(tmp_path) -> None:
    """Flat-A1 (paper, Table 7: Ours 191.37 > DKUC 176.96 > DKRL 161.59 > DKAC 10.89 >
    NNDM 3.83). Ours at 182.0 / 180.0 is 181.0 on average, 0.4 short of 191.37 - 10; DKRL
    above DKUC in both seeds (intervals [t - 2, t + 1]: apart in seed 0 only, where the gap
    is 5), NNDM above DKAC in seed 1 only (and not on average)."""
    seeds = [{"incremental": 182.0, "dkuc": 150.0, "dkrl": 155.0, "dkac": 60.0, "nndm": 50.0},
             {"incremental": 180.0, "dkuc": 150.0, "dkrl": 152.0, "dkac": 40.0, "nndm": 45.0}]
    for seed, t_sur in enumerate(seeds):
        _write(tmp_path, "flat-a1", seed, t_sur)
    text = flat_md(summarize(tmp_path / "flat-a1" / "cpu"))
    assert "181.0 against 191.4: not met, 0.4 steps short of 181.4 by the paper's T_sur" in text
    assert "Table 7): Ours 191.4 > DKUC 177.0 > DKRL 161.6 > DKAC 10.9 > NNDM 3.8" in text
    assert "here: Ours 181.0 > DKRL 153.5 > DKUC 150.0 > DKAC 50.0 > NNDM 47.5" in text
    assert "Pairs in the paper's order: 9 of 10." in text
    assert ("**reversed**: DKUC 150.0 <= DKRL 153.5 (paper 177.0 > 161.6), in 2 of 2 seeds, "
            "intervals apart in 1.") in text
    assert "DKAC 50.0 <= NNDM" not in text  # reversed in seed 1 only, not on average
    _write(tmp_path, "flat-go2", 0, {"incremental": 178.0})  # 175.58 is the bar
    assert "178.0 against 185.6: met by the paper's T_sur; 176.0 counting falls: met; target " \
        "**met**" in summarize(tmp_path / "flat-go2" / "cpu")


def test_a_target_met_by_the_joint_metric_with_the_robots_down_is_not_met(tmp_path) -> None:
    """Flat-H1 (paper 193.25): T_sur 199.3 by the joint criterion, every robot fallen by step
    70: the target is missed; the root errors stand beside the paper's (Table 10)."""
    m = _metrics("flat-h1", 0, {"incremental": 199.3})
    m["rows"]["incremental"]["tracking"]["0.0"].update(
        T_sur_or_fall=70.5, fall_share=1.0, fall_share_ci=[0.993, 1.0], E_RPE=0.5507,
        E_ROE=0.2766)
    folder = tmp_path / "flat-h1" / "cpu" / "seed0"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(m))
    text = flat_md(summarize(tmp_path / "flat-h1" / "cpu"))
    assert ("199.3 against 193.3: met by the paper's T_sur; 70.5 counting falls: not met, "
            "112.8 steps short of 183.3; target **not met** (both must meet it)") in text
    assert ("Ours' robots that fell: 100% [99%, 100%]; root errors E_RPE 0.5507 (paper "
            "0.0515), E_ROE 0.2766 (paper 0.0254).") in text
    for key in ("T_sur_or_fall", "fall_share", "fall_share_ci"):  # metrics before the falls
        del m["rows"]["incremental"]["tracking"]["0.0"][key]
    (folder / "metrics.json").write_text(json.dumps(m))
    assert "by the paper's T_sur (these metrics predate the fall metrics: **not judged**)" in \
        summarize(tmp_path / "flat-h1" / "cpu")


def test_typed_paper_values_give_the_papers_table_1_averages() -> None:
    """Tables 6-12 as typed here average to the paper's Table 1 row for Ours over the seven
    suites (T_sur 183.5, E_JrPE 0.0316), which catches a mistyped or swapped suite."""
    assert len(PAPER) == 7
    ours = [PAPER[suite]["incremental"] for suite in PAPER]
    assert sum(t for _, _, t in ours) / 7 == pytest.approx(183.5, abs=0.05)
    assert sum(e for e, _, _ in ours) / 7 == pytest.approx(0.0316, abs=5e-5)


def _run_metrics(seed: int, t_sur: dict[str, float], e_pre1: float) -> dict:
    tracking = {push: {"T_sur": v, "T_sur_ci": [v - 2, v + 2], "E_JrPE": 0.05, "E_JrAE": 60.0}
                for push, v in t_sur.items()}
    row = {"tracking": tracking, "E_pre": {"1": e_pre1, "15": 0.27}}
    return {"seed": seed, "suite": "flat-go2", "eval_references": 512,
            "rows": {"incremental": row}}


def test_compare_two_runs_row_by_row(tmp_path) -> None:
    """Seed-by-seed changes and their mean over the seeds both folders hold (seed 2 only in
    the first is left out)."""
    for seed, (before, after) in enumerate([(186.0, 195.5), (190.0, 188.0), (170.0, 0.0)]):
        (tmp_path / "a" / f"seed{seed}").mkdir(parents=True)
        (tmp_path / "a" / f"seed{seed}" / "metrics.json").write_text(
            json.dumps(_run_metrics(seed, {"0.0": before, "2.0": before - 60}, 0.209)))
        if seed < 2:
            (tmp_path / "b" / f"seed{seed}").mkdir(parents=True)
            (tmp_path / "b" / f"seed{seed}" / "metrics.json").write_text(
                json.dumps(_run_metrics(seed, {"0.0": after, "2.0": after - 50}, 0.175)))
    text = flat_md(compare_main([str(tmp_path / "a"), str(tmp_path / "b")]).read_text())
    assert "Seeds in both: [0, 1]" in text
    assert "| 0 | incremental | 0.0 | 186.0 [184.0, 188.0] | 195.5 [193.5, 197.5] | +9.5 |" \
        in text
    assert "0.209 -> 0.175" in text
    assert "| incremental | 0.0 | 2 | +3.8 | +9.5, -2.0 |" in text  # (9.5 - 2) / 2
    assert "| incremental | 2.0 | 2 | +13.8 | +19.5, +8.0 |" in text
    assert (tmp_path / "b" / "comparison.csv").read_text().count("\n") == 5  # header + 4
    other = json.loads((tmp_path / "b" / "seed1" / "metrics.json").read_text())
    other["eval_references"] = 64
    (tmp_path / "b" / "seed1" / "metrics.json").write_text(json.dumps(other))
    with pytest.raises(SystemExit, match="not evaluated alike"):
        compare_main([str(tmp_path / "a"), str(tmp_path / "b")])


def test_a_row_of_one_seed_only_is_summarised(tmp_path) -> None:
    """Rows added seed by seed (a later sitting): a row only seed 1 has still gets its line,
    its cell blank for seed 0 and its mean over the one seed that has it."""
    _write(tmp_path, "flat-go2", 0, {"incremental": 190.0})
    _write(tmp_path, "flat-go2", 1, {"incremental": 194.0, "dkrl": 170.0})
    text = flat_md(summarize(tmp_path / "flat-go2" / "cpu"))
    line = next(row for row in text.splitlines() if row.startswith("| dkrl"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:5] == ["", "170.0 [168.0, 171.0]", "170.0"]
    assert cells[-3] == "162.4"  # Table 8's DKRL beside it


def test_table_2_marks_the_seeds_a_chain_lacks(tmp_path) -> None:
    for seed, chains in ((0, {"incremental": [190.0, 195.0, 197.0]}),
                         (1, {"incremental": [189.0, 196.0, 198.0],
                              "no_dim_increment": [189.0, 193.5]})):
        _write(tmp_path, "flat-go2", seed, {"incremental": 197.0})
        path = tmp_path / "flat-go2" / "cpu" / f"seed{seed}" / "metrics.json"
        metrics = json.loads(path.read_text())
        metrics["chains"] = {c: {"eval_T_sur": v} for c, v in chains.items()}
        path.write_text(json.dumps(metrics))
    text = flat_md(summarize(tmp_path / "flat-go2" / "cpu"))
    table = text[text.index("## Table 2"):]
    assert "seeds 0 / 1" in table
    assert "| incremental | 190.0 / 189.0 | 195.0 / 196.0 | 197.0 / 198.0 |" in table
    # seed 0 has no ablation, seed 1 has two iterations of it: each cell says so
    assert "| no_dim_increment | - / 189.0 | - / 193.5 | - / - |" in table


def test_the_falls_table_follows_table_1(tmp_path) -> None:
    """Fall shares and T_sur_or_fall per row (reference rows included), one seed with its
    interval, several as mean ± sd; a suite whose metrics have no falls is left out."""
    falls = {"fall_share": 1.0, "T_sur_or_fall": 61.7, "T_sur_or_fall_ci": [60.5, 63.0]}
    for seed, (t, fell) in enumerate([(60.0, 0.5), (64.0, 0.25)]):
        m = _metrics("flat-g1", seed, {"incremental": 180.0, "replay": 170.0})
        m["rows"]["incremental"]["tracking"]["0.0"].update(
            fall_share=fell, T_sur_or_fall=t, T_sur_or_fall_ci=[t - 1, t + 1])
        m["rows"]["replay"]["tracking"]["0.0"].update(falls)
        folder = tmp_path / "flat-g1" / "cpu" / f"seed{seed}"
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps(m))
    _write(tmp_path, "flat-a1", 0, {"incremental": 180.0}, falls=False)  # older metrics
    text = flat_md(summarize_suites(tmp_path))
    table = text[text.index("## Falls beside T_sur"):text.index("## Targets per suite")]
    assert "| row | flat-g1 fell / T_sur_or_fall |" in table and "flat-a1" not in table
    assert "| Ours | 38% / 62.0 ± 2.8 |" in table  # (50 + 25) / 2 %, sd of 60, 64
    assert "| replay (reference actions) | 100% / 61.7 ± 0.0 |" in table

