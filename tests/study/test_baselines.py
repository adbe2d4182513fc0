"""The side-by-side baseline study: table, report section, CLI."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

import vlmsearch.planning.pouct as pouct_module
from vlmsearch.cli import main
from vlmsearch.errors import ConfigError
from vlmsearch.study.baselines import (
    REFERENCE,
    baseline_table,
    default_groups,
    report_section,
    table_lines,
)


def _trials() -> pd.DataFrame:
    def row(cond: str, i: int, ok: bool, steps: int, ms: float) -> dict[str, object]:
        return {"condition": cond, "trial": i, "converged": ok, "correct": ok, "steps": steps,
                "vlm_queries": 10, "plan_ms_median": ms}  # fmt: skip

    # the reference: correct in 3 of 4 at 100 steps; a slow baseline on seeds 0-1, timeouts
    rows = [row(REFERENCE, i, i < 3, 100 if i < 3 else 50, 1.0) for i in range(4)]
    rows += [row("slow", i, False, 50, 1000.0) for i in range(2)]
    return pd.DataFrame(rows)


def test_table_pairs_each_condition_with_the_reference_on_shared_seeds() -> None:
    labels = {REFERENCE: "Balanced", "slow": "Slow"}
    table = baseline_table(_trials(), labels, t_max=400).set_index("condition")
    ref, slow = table.loc[REFERENCE], table.loc["slow"]
    assert ref["n"] == 4 and ref["correct_rate"] == 0.75
    assert ref["mean_time"] == pytest.approx((3 * 100 + 400) / 4)  # a timeout counts T_max
    assert pd.isna(ref.get("paired_n"))
    assert slow["paired_n"] == 2  # only seeds 0 and 1 are shared
    assert slow["d_correct_vs_ref"] == pytest.approx(-1.0)  # reference correct on both
    assert slow["d_time_vs_ref"] == pytest.approx(300.0)
    assert slow["plan_ms_per_step"] == 1000.0
    assert slow["p_correct_vs_ref"] == pytest.approx(0.5)  # 2 discordant pairs, both one way
    lines = table_lines(baseline_table(_trials(), labels, t_max=400))
    assert "reference" in lines[2] and "-100 pts (2; p = 0.50)" in lines[3] and "+300" in lines[3]


def test_groups_are_checked() -> None:
    assert [g.name for g in default_groups()] == ["field", "pouct", "pouct-1s", "pouct-sims"]
    assert [g.name for g in default_groups(pouct=False)] == ["field"]
    with pytest.raises(ConfigError):
        default_groups(0)


def test_report_section_only_with_results_and_the_extra(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    assert report_section(tmp_path) == []
    (tmp_path / "baselines").mkdir()
    table = baseline_table(_trials(), {REFERENCE: "Balanced", "slow": "Slow"}, t_max=400)
    table.to_csv(tmp_path / "baselines" / "baselines.csv", index=False)
    monkeypatch.setattr(pouct_module, "pomdp_available", lambda: True)
    section = report_section(tmp_path)
    assert section[0].startswith("## Baselines") and any("Slow" in line for line in section)
    monkeypatch.setattr(pouct_module, "pomdp_available", lambda: False)
    assert report_section(tmp_path) == []


def test_baseline_study_cli(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    out = tmp_path / "b"
    argv = ["baseline-study", "--preset", "quick", "--trials", "2", "--pouct-trials", "1",
            "--pouct-slow-trials", "1", "--executor", "serial", "--no-progress", "--out",
            str(out), "--set", "search.t_max=3"]  # fmt: skip
    assert main(argv) == 0
    table = pd.read_csv(out / "baselines.csv")
    assert len(table) == 13 and (out / "baselines.png").is_file()
    n = dict(zip(table["condition"], table["n"], strict=True))
    assert n["frontier"] == 2 and n["pouct-budget_ms=100"] == 1 and n["pouct-budget_ms=1000"] == 1
    assert "Frontier" in capsys.readouterr().out
    assert main(argv) == 0  # resumes: nothing new to run


def test_baseline_study_bad_input_is_one_line(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "b"
    assert main(["baseline-study", "--trials", "0", "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists()
