"""The report's §V-B table: every stated number, ours with its interval, inside/outside."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vlmsearch.study.paper_table import FIT_TARGETS, paper_rows, paper_table_lines


def _trials(conv: dict[str, list[bool]], correct: dict[str, list[bool]]) -> pd.DataFrame:
    rows = []
    for cond, cs in conv.items():
        for i, c in enumerate(cs):
            rows.append({"condition": cond, "trial": i, "seed": i, "converged": c,
                         "correct": correct[cond][i], "candidates_discovered": 6 + i % 3,
                         "vlm_queries": 12 + i % 5})  # fmt: skip
    return pd.DataFrame(rows)


def test_rows_intervals_and_roles() -> None:
    n = 40
    conv = {
        "random": [i < 8 for i in range(n)],  # 20 %: exactly the paper
        "coverage": [True] * n,  # 100 %: outside 72.7 %
        "eig-0.5-0.5": [i < 34 for i in range(n)],
        "eig-1-0": [True] * n,
        "eig-0-1": [True] * n,
    }
    correct = {k: list(v) for k, v in conv.items()}
    rows = {r.name: r for r in paper_rows(_trials(conv, correct))}
    r = rows["random converged"]
    assert r.ours == 0.2 and r.inside and r.role == "fit target" and r.n == n
    assert 0.10 < r.ci_low < 0.2 < r.ci_high < 0.36  # Wilson at 8/40
    assert rows["coverage converged"].inside is False
    assert rows["Balanced (.5,.5) correct"].ours == 34 / 40
    assert (
        rows["Balanced (.5,.5) correct"].inside
        and rows["Balanced (.5,.5) correct"].role == "prediction"
    )
    acc = rows["Balanced (.5,.5) accuracy among converged"]
    assert acc.n == 34 and acc.ours == 1.0
    diff = rows["Balanced correct − Random converged (pp, paired)"]
    assert np.isclose(diff.ours, 34 / 40 - 8 / 40) and diff.ci_low <= diff.ours <= diff.ci_high
    text = "\n".join(paper_table_lines(list(rows.values())))
    assert "**outside**" in text and "fit target" in text and "prediction" in text
    assert set(rows) >= FIT_TARGETS


def test_the_strict_rule_refuses_what_only_a_skewed_interval_reaches() -> None:
    """40/40 against 75-92.5 %: the Wilson interval [91.2, 100] overlaps the range (inside),
    but the point estimate is 7.5 points past it, more than the half-width (4.4): not
    strictly inside. A symmetric case agrees under both rules."""
    n = 40
    conv = {"eig-0.5-0.5": [True] * n, "eig-1-0": [i < 34 for i in range(n)]}
    rows = {r.name: r for r in paper_rows(_trials(conv, {k: list(v) for k, v in conv.items()}))}
    full = rows["Balanced (.5,.5) converged"]
    assert full.ours == 1.0 and full.inside and full.inside_strict is False
    assert np.isclose(full.gap, 1.0 - 0.925) and full.gap > (full.ci_high - full.ci_low) / 2
    mid = rows["Spatial-EIG (1,0) converged"]  # 85 %: inside the range itself
    assert mid.inside and mid.inside_strict and mid.gap == 0.0
    assert rows["Balanced (.5,.5) correct"].inside is False  # 100 % vs 85 %: out either way
    assert rows["Balanced (.5,.5) correct"].inside_strict is False
    text = "\n".join(paper_table_lines(list(rows.values())))
    assert "| strictly? |" in text and "strictly)" in text
