"""Inferential statistics against hand-computed references (study.stats, search_summary)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from vlmsearch.study.conditions import PAPER_CONDITIONS
from vlmsearch.study.search_summary import (
    comparison_pairs,
    paired_tests,
    summarize,
    survival_table,
)
from vlmsearch.study.stats import (
    bca_mean_interval,
    holm,
    kaplan_meier,
    mcnemar_exact,
    restricted_mean,
    wilcoxon_signed_rank,
    wilson_interval,
)


def test_wilson_matches_the_closed_form() -> None:
    # 8/8: centre (k + z²/2)/(n + z²), half-width 0 at the top -> [n/(n+z²), 1]
    z = 1.959963984540054
    lo, hi = wilson_interval(8, 8)
    assert lo == pytest.approx(8 / (8 + z * z), abs=1e-9) and hi == pytest.approx(1.0)
    assert round(lo, 2) == 0.68
    k, n = 9, 40
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert wilson_interval(k, n) == pytest.approx((centre - half, centre + half), abs=1e-9)


def test_kaplan_meier_by_hand() -> None:
    # times 2, 3, 3(censored), 5, 8(censored): S(2)=4/5, S(3)=4/5*3/4=3/5, S(5)=3/5*1/2=3/10
    km = kaplan_meier([2, 3, 3, 5, 8], [True, True, False, True, False])
    assert list(km.time) == [2, 3, 5]
    assert list(km.at_risk) == [5, 4, 2] and list(km.events) == [1, 1, 1]
    assert km.survival == pytest.approx([0.8, 0.6, 0.3])
    # Greenwood: S² Σ d/(n(n−d)): at 5 → 0.09 (1/20 + 1/12 + 1/2)
    assert km.se[-1] == pytest.approx(math.sqrt(0.09 * (1 / 20 + 1 / 12 + 1 / 2)))
    assert km.at(0) == 1.0 and km.at(2.5) == 0.8 and km.at(100) == pytest.approx(0.3)
    assert km.median == 5.0
    assert np.all((km.low <= km.survival) & (km.survival <= km.high))
    # RMST to 8: 1·2 + 0.8·1 + 0.6·2 + 0.3·3 = 4.9
    rmst, lo, hi = restricted_mean(km, 8)
    assert rmst == pytest.approx(4.9) and lo < rmst < hi


def test_restricted_mean_censored_only_at_tau_is_the_capped_mean() -> None:
    """Censoring only at τ: RMST = mean(min(T, τ)), its variance the plug-in σ²/n."""
    rng = np.random.default_rng(3)
    t_max = 400
    steps = rng.integers(20, 500, size=40)
    conv = steps < t_max
    times = np.where(conv, steps, t_max).astype(float)
    km = kaplan_meier(times, conv)
    rmst, lo, hi = restricted_mean(km, t_max)
    assert rmst == pytest.approx(times.mean())
    se = math.sqrt(times.var() / len(times))  # ddof = 0
    assert (hi - lo) / 2 == pytest.approx(1.959963984540054 * se, rel=1e-9)
    assert math.isnan(kaplan_meier([400, 400], [False, False]).median)


def test_mcnemar_exact_reference() -> None:
    # 1 vs 7 discordant: p = 2 · P(X ≤ 1 | n=8, 1/2) = 2 · 9/256
    a = [True] * 2 + [True] + [False] * 7 + [False] * 3
    b = [True] * 2 + [False] + [True] * 7 + [False] * 3
    r = mcnemar_exact(a, b)
    assert (r.a_better, r.b_better, r.n_pairs) == (1, 7, 13)
    assert r.p == pytest.approx(2 * 9 / 256)
    assert r.effect == pytest.approx(6 / 13)
    assert mcnemar_exact([True, False], [True, False]).p == 1.0
    assert mcnemar_exact([True] * 3, [False] * 3).p == pytest.approx(0.25)


def test_wilcoxon_reference() -> None:
    # differences b − a: +1, −2, −3, −4, −5 (one zero dropped): W+ = 1, exact p = 2·2/32
    a = [10, 10, 10, 10, 10, 10]
    b = [11, 8, 7, 6, 5, 10]
    r = wilcoxon_signed_rank(a, b)
    assert r.statistic == 1.0 and r.p == pytest.approx(4 / 32)
    assert (r.a_better, r.b_better) == (1, 4)
    assert wilcoxon_signed_rank([400, 400], [400, 400]).p == 1.0


def test_holm_by_hand() -> None:
    adj = holm([0.01, 0.04, 0.03, 0.005])
    # sorted .005·4=.02, .01·3=.03, .03·2=.06, .04·1=.04 → running max .02 .03 .06 .06
    assert adj == pytest.approx([0.03, 0.06, 0.06, 0.02])
    both = holm([0.2, float("nan"), 0.9])
    assert math.isnan(both[1]) and both[[0, 2]] == pytest.approx([0.4, 0.9])
    assert np.all(holm([0.5, 0.6, 0.7]) <= 1.0)


def test_bca_interval() -> None:
    rng = np.random.default_rng(0)
    x = rng.exponential(10.0, size=60)
    lo, hi = bca_mean_interval(x, np.random.default_rng(1))
    assert lo < x.mean() < hi
    # deterministic for one generator seed
    assert (lo, hi) == bca_mean_interval(x, np.random.default_rng(1))
    assert bca_mean_interval([3.0, 3.0, 3.0], np.random.default_rng(0)) == (3.0, 3.0)
    assert all(math.isnan(v) for v in bca_mean_interval([1.0], np.random.default_rng(0)))


def test_summary_columns_and_intervals(synthetic_trials: pd.DataFrame) -> None:
    s = summarize(synthetic_trials, PAPER_CONDITIONS, 400)
    for col in ("converged_rate", "correct_rate", "accuracy_among_converged", "rate_correct"):
        assert np.all(s[f"{col}_lo"] <= s[col] + 1e-12) and np.all(s[col] <= s[f"{col}_hi"] + 1e-12)
    assert np.all(s["time_ci_low"] <= s["mean_time"]) and np.all(s["mean_time"] <= 400)
    assert list(s["beta_share"].iloc[2:]) == [0.0, 0.25, 0.5, 0.75, 1.0]
    # same data, same seed → same table
    pd.testing.assert_frame_equal(s, summarize(synthetic_trials, PAPER_CONDITIONS, 400))


def test_survival_table_spans_zero_to_t_max(synthetic_trials: pd.DataFrame) -> None:
    sv = survival_table(synthetic_trials, PAPER_CONDITIONS, 400)
    for _, c in sv.groupby("condition"):
        assert c["time"].iloc[0] == 0 and c["survival"].iloc[0] == 1.0
        assert c["time"].iloc[-1] == 400
        assert np.all(np.diff(c["survival"].to_numpy()) <= 0)


def test_paired_tests_families_and_holm(synthetic_trials: pd.DataFrame) -> None:
    pairs = comparison_pairs(PAPER_CONDITIONS)
    assert len(pairs) == 5 + 5 + 4
    assert next((a.key, b.key) for f, a, b in pairs if f == "adjacent β") == (
        "eig-1-0",
        "eig-0.75-0.25",
    )
    t = paired_tests(synthetic_trials, PAPER_CONDITIONS, 400)
    assert len(t) == 3 * 14
    for _, block in t.groupby("outcome"):
        assert np.allclose(block["p_holm"], holm(block["p_value"].to_numpy()))
        assert np.all(block["p_holm"] >= block["p_value"] - 1e-15)
    vs_random = t[(t["outcome"] == "converged") & (t["condition_a"] == "random")]
    assert vs_random["significant"].all()  # 20 % vs 90 % on 20 pairs
