"""The study pages of the documentation describe every column the studies write, no more."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from vlmsearch.study.conditions import PAPER_CONDITIONS
from vlmsearch.study.engine import cell_key
from vlmsearch.study.interface_answers import ANSWER_COLUMNS
from vlmsearch.study.interface_metrics import METRICS_COLUMNS
from vlmsearch.study.search_summary import (
    PAIRED_COLUMNS,
    SURVIVAL_COLUMNS,
    summarize,
    with_intervals,
)
from vlmsearch.study.sweep import parse_grid, summarize_cells
from vlmsearch.study.trial import TIMING_FIELDS, TRIAL_FIELDS

DOCS = Path(__file__).resolve().parents[2] / "docs"
_HEADING = re.compile(r"^#+ `([^`]+)`\s*$")
_ROW = re.compile(r"^\| `([^`]+)` \|")


def documented(page: str) -> dict[str, list[str]]:
    """File name → the columns its table lists, from the `### \\`file\\`` sections of a page."""
    out: dict[str, list[str]] = {}
    current: str | None = None
    for line in (DOCS / page).read_text().splitlines():
        if m := _HEADING.match(line):
            current = m.group(1)
            out[current] = []
        elif line.startswith("#"):
            current = None
        elif current is not None and (m := _ROW.match(line)):
            out[current].append(m.group(1))
    return out


def _header(path: str) -> list[str]:
    return list(pd.read_csv(DOCS / path, nrows=0).columns)


def test_search_study_columns(synthetic_trials: pd.DataFrame) -> None:
    doc = documented("studies/search.md")
    summary = summarize(synthetic_trials, PAPER_CONDITIONS, 400)
    assert doc["trials.csv"] == list(TRIAL_FIELDS)
    assert doc["timing.csv"] == list(TIMING_FIELDS)
    assert doc["summary.csv"] == list(summary.columns)
    assert doc["survival.csv"] == list(SURVIVAL_COLUMNS)
    assert doc["paired_tests.csv"] == list(PAIRED_COLUMNS)


def test_with_intervals_follows_each_summary_column_with_its_interval(
    synthetic_trials: pd.DataFrame,
) -> None:
    summary = summarize(synthetic_trials, PAPER_CONDITIONS, 400)
    cols = with_intervals(["correct_rate", "mean_time", "plan_ms_median"], summary)
    assert cols == [
        "correct_rate", "correct_rate_lo", "correct_rate_hi",
        "mean_time", "time_ci_low", "time_ci_high", "time_restricted_at",
        "plan_ms_median",
    ]  # fmt: skip
    assert set(cols) <= set(summary.columns)


def test_interface_study_columns() -> None:
    doc = documented("studies/interface.md")
    assert doc["metrics.csv"] == list(METRICS_COLUMNS)
    assert doc["answers.parquet"] == list(ANSWER_COLUMNS)


def test_sweep_columns(synthetic_trials: pd.DataFrame) -> None:
    axes = parse_grid(["sensor.p_detect=0.6"])
    key = cell_key([("sensor.p_detect", "0.6")])
    cells = summarize_cells(synthetic_trials.assign(cell=key), axes, PAPER_CONDITIONS, {key: 400})
    swept = [a.key for a in axes]
    assert documented("studies/sweep.md")["cells.csv"] == [
        c for c in cells.columns if c not in swept
    ]


@pytest.mark.parametrize(
    ("page", "name", "example", "extra"),
    [
        ("studies/query.md", "query_summary.csv", "querying/query_summary.csv", ()),
        ("studies/stop.md", "stop_summary.csv", "stopping/stop_summary.csv", ()),
        (
            "studies/fit_columns.md",
            "fit.csv",
            "fit/fit.csv",
            ("sensor.p_detect", "blur.distance_slope", "vlm.persistent_rate"),
        ),
        (
            "studies/fit_columns.md",
            "queries.csv",
            "fit/queries.csv",
            ("sensor.p_detect", "blur.distance_slope", "vlm.persistent_rate"),
        ),
    ],
)
def test_columns_of_the_recorded_outputs(page: str, name: str, example: str, extra: tuple) -> None:
    """Against the headers of the outputs recorded in docs/ by the studies themselves."""
    assert documented(page)[name] == [c for c in _header(example) if c not in extra]
