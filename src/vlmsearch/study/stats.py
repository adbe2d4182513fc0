"""Inferential statistics of the studies, as pure functions of arrays (no tables, no files).

Rates get Wilson score intervals (`wilson_interval`), means a BCa bootstrap interval (or
the percentile bootstrap, `bootstrap_mean_ci`), times to resolution a Kaplan–Meier curve
with the restricted mean time and its Greenwood interval (non-converged trials are
*censored* at T_max, not observed there), paired conditions an exact McNemar test
(binary outcomes) or a Wilcoxon signed-rank test (times), and families of tests a Holm
step-down correction.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "KaplanMeier",
    "PairedTest",
    "bca_mean_interval",
    "bootstrap_interval",
    "bootstrap_mean_ci",
    "holm",
    "kaplan_meier",
    "mcnemar_exact",
    "restricted_mean",
    "time_to_resolution",
    "wilcoxon_signed_rank",
    "wilson_interval",
]

_Z95 = 1.959963984540054  # the 0.975 quantile of the standard normal


def bca_mean_interval(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    *,
    n_resamples: int = 2000,
    level: float = 0.95,
) -> tuple[float, float]:
    """Bias-corrected and accelerated (BCa) bootstrap interval of the mean.

    `scipy.stats.bootstrap(method="BCa")` (Efron & Tibshirani 1993, §14.3): percentile
    bounds shifted by the bias correction z0 and the jackknife acceleration a, which keeps
    its coverage near nominal for skewed data where the plain percentile interval does
    not. Constant data give the degenerate interval (mean, mean); fewer than two values
    give (NaN, NaN).
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return float("nan"), float("nan")
    if np.ptp(v) == 0.0:
        return float(v[0]), float(v[0])
    from scipy.stats import bootstrap

    with warnings.catch_warnings():  # near-constant resamples: scipy warns and we accept it
        warnings.simplefilter("ignore")
        res = bootstrap(
            (v,),
            np.mean,
            confidence_level=level,
            n_resamples=n_resamples,
            method="BCa",
            rng=rng,
        )
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa undefined: fall back honestly
        return float("nan"), float("nan")
    return lo, hi


def bootstrap_interval(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    statistic: Callable[[np.ndarray], np.ndarray],
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    min_n: int = 1,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of `statistic` over rows of `values` resampled together.

    `values` is 1-D, or 2-D with one row per trial (paired columns resample as pairs);
    `statistic` maps the (n_boot, n, ...) resamples to n_boot values; NaNs among them are
    left out. Fewer than `min_n` rows give (NaN, NaN) without drawing from `rng`.
    """
    v = np.asarray(values, dtype=float)
    n = len(v)
    if n == 0 or n < min_n:
        return float("nan"), float("nan")
    idx = rng.integers(0, n, size=(n_boot, n))
    stat = statistic(v[idx])
    lo, hi = np.nanpercentile(stat, [(1 - level) / 2 * 100, (1 + level) / 2 * 100])
    return float(lo), float(hi)


def bootstrap_mean_ci(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    min_n: int = 1,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of `values` (e.g. time to resolution)."""
    return bootstrap_interval(
        values, rng, lambda x: x.mean(axis=1), n_boot=n_boot, level=level, min_n=min_n
    )


def time_to_resolution(steps: ArrayLike, converged: ArrayLike, t_max: ArrayLike) -> np.ndarray:
    """Steps to resolution, a trial that did not converge counted at `t_max` (float array).

    `t_max` may be one horizon or one per trial. This is the censored time of
    `kaplan_meier` (every censoring at T_max) and the "mean time" of the study tables.
    """
    conv = np.asarray(converged, dtype=bool)
    return np.where(conv, np.asarray(steps, dtype=float), t_max).astype(float)


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate k/n (NaN, NaN when n = 0).

    Uses `scipy.stats.binomtest(...).proportion_ci(method="wilson")`: unlike the normal
    approximation it stays inside [0, 1] and is honest at k = 0 or k = n (8/8 → [0.68, 1]).
    """
    if n <= 0:
        return float("nan"), float("nan")
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class KaplanMeier:
    """A Kaplan–Meier survival curve S(t) = P(not yet resolved after t steps).

    Arrays run over the distinct event times `time` (ascending): `at_risk` trials still
    unresolved just before, `events` resolved at that time, `survival` S(t) just after,
    `se` its Greenwood standard error and `low`/`high` the 95 % log–log interval.
    """

    time: np.ndarray
    at_risk: np.ndarray
    events: np.ndarray
    survival: np.ndarray
    se: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: int

    def at(self, t: float) -> float:
        """S(t): the curve's value at time `t` (right-continuous step function)."""
        i = int(np.searchsorted(self.time, t, side="right"))
        return 1.0 if i == 0 else float(self.survival[i - 1])

    @property
    def median(self) -> float:
        """The first time with S(t) ≤ 0.5; NaN when the curve never gets there."""
        hit = np.nonzero(self.survival <= 0.5)[0]
        return float(self.time[hit[0]]) if hit.size else float("nan")


def kaplan_meier(
    times: Sequence[float] | np.ndarray, observed: Sequence[bool] | np.ndarray
) -> KaplanMeier:
    """Product-limit estimate S(t) = Π_{t_j ≤ t} (1 − d_j / n_j) with Greenwood's variance.

    `times` are the times to the event or to censoring, `observed` says which: True for an
    event (the trial converged at that step), False for a censored trial (still unresolved
    then — here, at T_max). Greenwood: Var S(t) = S(t)² Σ_{t_j ≤ t} d_j / (n_j (n_j − d_j)).
    The 95 % interval uses the log(−log S) transform (Kalbfleisch & Prentice), which stays
    inside [0, 1]; where S is 0 or 1 the interval collapses to that value.
    """
    t = np.asarray(times, dtype=float)
    e = np.asarray(observed, dtype=bool)
    if t.shape != e.shape or t.ndim != 1:
        raise ValueError("times and observed must be 1-D and of the same length")
    ev_times = np.unique(t[e])
    at_risk = np.array([(t >= u).sum() for u in ev_times], dtype=np.int64)
    events = np.array([((t == u) & e).sum() for u in ev_times], dtype=np.int64)
    surv = np.cumprod(1.0 - events / at_risk) if ev_times.size else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(at_risk > events, events / (at_risk * (at_risk - events)), 0.0)
        green = np.cumsum(terms)
        se = surv * np.sqrt(green)
        # log–log interval: exp(−exp(log(−log S) ± z · se_loglog))
        inner = (surv > 0) & (surv < 1)
        se_ll = np.where(inner, np.sqrt(green) / np.abs(np.log(np.where(inner, surv, 0.5))), 0.0)
        ll = np.log(-np.log(np.where(inner, surv, 0.5)))
        low = np.where(inner, np.exp(-np.exp(ll + _Z95 * se_ll)), surv)
        high = np.where(inner, np.exp(-np.exp(ll - _Z95 * se_ll)), surv)
    return KaplanMeier(ev_times, at_risk, events, surv, se, low, high, int(t.size))


def restricted_mean(km: KaplanMeier, tau: float) -> tuple[float, float, float]:
    """(RMST, low, high): restricted mean time ∫₀^τ S(t) dt with its 95 % interval.

    The variance is the standard Greenwood-type estimate
    Σ_{t_j ≤ τ} A_j² d_j / (n_j (n_j − d_j)) with A_j = ∫_{t_j}^τ S(t) dt, and the interval
    RMST ± 1.96 se clipped to [0, τ]. When every censored trial is censored at τ (as here:
    non-converged at T_max) the RMST equals the mean of min(time, τ) — the old "mean time,
    non-converged counted at T_max" — but it is now read for what it is: the expected time
    to resolution within the budget τ, and its interval accounts for the censoring.
    """
    if km.n == 0:
        return float("nan"), float("nan"), float("nan")
    keep = km.time <= tau
    t = km.time[keep]
    s = km.survival[keep]
    edges = np.concatenate([[0.0], t, [float(tau)]])
    levels = np.concatenate([[1.0], s])
    pieces = levels * np.diff(edges)  # area of each step on [edge_i, edge_{i+1})
    rmst = float(pieces.sum())
    # A_j = area from t_j to tau = the pieces after event j
    tail = np.cumsum(pieces[::-1])[::-1][1:]
    n, d = km.at_risk[keep], km.events[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where((n > d) & (tail > 0), tail**2 * d / (n * (n - d)), 0.0)
    se = math.sqrt(float(terms.sum()))
    return rmst, max(0.0, rmst - _Z95 * se), min(float(tau), rmst + _Z95 * se)


@dataclass(frozen=True)
class PairedTest:
    """One paired comparison of two conditions on the same seeds.

    `statistic` is the test's own (McNemar: the smaller discordant count; Wilcoxon: the
    smaller signed-rank sum). `a_better`/`b_better` count the pairs where only one side
    succeeded (McNemar) or was faster (Wilcoxon); `effect` is the paired difference b − a
    (of rates, or the median time difference). `p` is two-sided and uncorrected.
    """

    test: str
    n_pairs: int
    a_better: int
    b_better: int
    effect: float
    statistic: float
    p: float


def mcnemar_exact(a: Sequence[bool] | np.ndarray, b: Sequence[bool] | np.ndarray) -> PairedTest:
    """Exact (binomial) McNemar test of paired binary outcomes `a`, `b` (same seeds).

    Only discordant pairs inform the test: with n10 = #(a ∧ ¬b) and n01 = #(¬a ∧ b),
    under H0 n10 ~ Binomial(n10 + n01, 1/2), and p = min(1, 2 · P(X ≤ min(n10, n01)))
    (`scipy.stats.binomtest`, two-sided: exactly 1 when |n10 − n01| ≤ 1, where the doubled
    tail summed in floating point gave 1 − 2⁻⁵²). No discordant pairs give p = 1.
    """
    x = np.asarray(a, dtype=bool)
    y = np.asarray(b, dtype=bool)
    if x.shape != y.shape:
        raise ValueError("paired outcomes must have the same length")
    n10, n01 = int((x & ~y).sum()), int((~x & y).sum())
    m = n10 + n01
    if m == 0:
        p = 1.0
    else:
        from scipy.stats import binomtest

        p = float(binomtest(n10, m, 0.5).pvalue)
    effect = float(y.mean() - x.mean()) if x.size else float("nan")
    return PairedTest("McNemar exact", int(x.size), n10, n01, effect, float(min(n10, n01)), p)


def wilcoxon_signed_rank(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
) -> PairedTest:
    """Wilcoxon signed-rank test of paired values (here times to resolution, b − a).

    Zero differences (e.g. both censored at T_max) are dropped (Wilcoxon's convention);
    the p-value is exact for up to 50 pairs without tied magnitudes and otherwise from the
    normal approximation with the tie correction (scipy's "exact" is not exact with ties).
    Censored times enter at T_max: since every censoring is at T_max, the sign of each
    difference is right and only some magnitudes are lower bounds.
    All differences zero give p = 1.
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError("paired values must have the same length")
    diff = y - x
    nz = diff[diff != 0]
    a_better, b_better = int((diff > 0).sum()), int((diff < 0).sum())
    effect = float(np.median(diff)) if diff.size else float("nan")
    if nz.size == 0:
        return PairedTest("Wilcoxon signed-rank", int(x.size), a_better, b_better, effect, 0.0, 1.0)
    from scipy.stats import wilcoxon

    # exact null distribution only where it is exact (no tied magnitudes, n <= 50); else the
    # normal approximation with scipy's tie correction
    exact = nz.size <= 50 and np.unique(np.abs(nz)).size == nz.size
    method: Any = "exact" if exact else "asymptotic"  # the stubs know only the old "approx"
    res = wilcoxon(nz, zero_method="wilcox", method=method)
    return PairedTest(
        "Wilcoxon signed-rank",
        int(x.size),
        a_better,
        b_better,
        effect,
        float(res.statistic),
        float(res.pvalue),
    )


def holm(pvalues: Sequence[float] | np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control), NaNs left out.

    Sorted ascending p_(1) ≤ … ≤ p_(m): adjusted p_(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j)),
    returned in the input order.
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(scaled)
    return out
