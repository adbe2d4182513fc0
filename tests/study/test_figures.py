"""Study figures: IEEE column widths, fonts ≥ 7 pt, PNG + PDF + SVG, report wording."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import PAPER_CONDITIONS
from vlmsearch.study.figures import (
    DOUBLE_COLUMN_IN,
    FORMATS,
    MIN_FONT_PT,
    SINGLE_COLUMN_IN,
    figure_formats,
    small_texts,
)
from vlmsearch.study.plots import MIN_BIN_ANSWERS, plot_interface_study, plot_reliability
from vlmsearch.study.report import findings
from vlmsearch.study.report_tables import fmt_range, interface_table_lines
from vlmsearch.study.search_plots import plot_beta_trend, plot_search_outcomes
from vlmsearch.study.search_summary import summarize, survival_table


@pytest.fixture(autouse=True)
def _every_format(monkeypatch: pytest.MonkeyPatch) -> None:
    """This module checks the PDF and SVG copies the suite otherwise skips (conftest.py)."""
    monkeypatch.delenv("VLMSEARCH_FIGURES", raising=False)


@pytest.mark.parametrize(
    ("value", "want"),
    [(None, FORMATS), ("", FORMATS), ("png", ("png",)), ("SVG, png", ("png", "svg"))],
)
def test_figure_formats_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, value: str | None, want: tuple[str, ...]
) -> None:
    if value is not None:
        monkeypatch.setenv("VLMSEARCH_FIGURES", value)
    assert figure_formats() == want


@pytest.mark.parametrize("value", ["pdf", "png,jpg", ","])
def test_bad_figure_formats_are_one_line_and_exit_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    from vlmsearch.cli import main

    monkeypatch.setenv("VLMSEARCH_FIGURES", value)
    with pytest.raises(ConfigError, match="png among them"):
        figure_formats()
    assert main(["list", "planners"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "VLMSEARCH_FIGURES" in err


def _check(fig, path: Path, width: float) -> None:  # type: ignore[no-untyped-def]
    assert fig.get_figwidth() == pytest.approx(width)
    assert small_texts(fig, MIN_FONT_PT) == []
    for ext in ("png", "pdf", "svg"):
        assert path.with_suffix(f".{ext}").stat().st_size > 1000
    # the PDF page is the printed size: 72 pt per inch
    box = re.search(rb"MediaBox \[ *0 0 ([0-9.]+) ", path.with_suffix(".pdf").read_bytes())
    assert box is not None and float(box.group(1)) == pytest.approx(72 * width)


def test_search_figures(tmp_path: Path, synthetic_trials: pd.DataFrame) -> None:
    tr = synthetic_trials
    s = summarize(tr, PAPER_CONDITIONS, 400)
    fig = plot_search_outcomes(
        s, survival_table(tr, PAPER_CONDITIONS, 400), tmp_path / "o.png", t_max=400
    )
    _check(fig, tmp_path / "o.png", DOUBLE_COLUMN_IN)
    # the outcome panel names every condition on its x axis
    ticks = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert ticks == [c.label for c in PAPER_CONDITIONS]
    fig = plot_beta_trend(s, tmp_path / "b.png", t_max=400)
    _check(fig, tmp_path / "b.png", SINGLE_COLUMN_IN)
    # same data → same PDF/SVG bytes (no dates inside)
    first = (tmp_path / "b.svg").read_bytes()
    plot_beta_trend(s, tmp_path / "b.png", t_max=400)
    assert (tmp_path / "b.svg").read_bytes() == first


def _interface_tables() -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(0)
    rows, metrics = [], []
    for iface in ("direct-score", "sampling"):
        for cond in ("blur-uniform", "sharp"):
            for _i in range(200):
                conf = float(rng.choice([0.95, 0.55, 0.35], p=[0.9, 0.08, 0.02]))
                true = int(rng.random() > conf)
                rows.append({"interface": iface, "condition": cond, "error": "",
                             "distribution": [conf, 1 - conf], "true_index": true})  # fmt: skip
            m = {k: 0.5 for k in ("accuracy", "nll", "brier", "ece", "fcr", "coverage")}
            m |= {f"{k}_{e}": v for k, v in m.items() for e, v in (("lo", 0.4), ("hi", 0.6))}
            metrics.append({"interface": iface, "condition": cond, "attribute": "all", **m})
    return pd.DataFrame(metrics), pd.DataFrame(rows)


def test_interface_figures_and_sparse_bins(tmp_path: Path) -> None:
    metrics, answers = _interface_tables()
    plot_interface_study(metrics, answers, tmp_path / "interfaces.png", title="t")
    for ext in ("png", "pdf", "svg"):
        assert (tmp_path / f"interfaces.{ext}").exists()
        assert (tmp_path / f"reliability.{ext}").exists()
    fig = plot_reliability(metrics, answers, tmp_path / "r.png")
    _check(fig, tmp_path / "r.png", DOUBLE_COLUMN_IN)
    # the 0.3 bin holds < 10 answers: drawn as a grey open marker, not on the curve
    ax = fig.axes[0]
    curve = next(ln for ln in ax.get_lines() if ln.get_linestyle() == "-")
    xs = np.asarray(curve.get_xdata(), dtype=float)
    assert np.isnan(xs[3]) and np.isfinite(xs[9])
    greys = [
        ln for ln in ax.get_lines() if ln.get_markeredgecolor() == "0.6" and len(ln.get_xdata())
    ]
    assert greys and MIN_BIN_ANSWERS == 10


def test_report_wording(synthetic_trials: pd.DataFrame) -> None:
    assert fmt_range(1.0, 1.0, pct=True, digits=0) == "100 %"
    assert fmt_range(0.8, 0.95, pct=True, digits=0) == "80–95 %"
    s = summarize(synthetic_trials, PAPER_CONDITIONS, 400)
    assert {v for _, v, _ in findings(s)} != {"not enough trials to judge"}  # 20 trials: judged
    few = s.assign(n_trials=8)
    out = findings(few)
    assert out and all(v == "not enough trials to judge" for _, v, _ in out)
    assert not any("mean_" in e for _, _, e in out)  # readable names, not raw columns
    metrics, _ = _interface_tables()
    part = metrics[metrics["condition"] == "sharp"]
    assert "paper" not in interface_table_lines(part, None)[0]
    assert "paper" in interface_table_lines(part, {"direct-score": {"accuracy": 0.929}})[0]
