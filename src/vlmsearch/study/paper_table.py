"""Every number the paper states in §V-B beside ours, with 95 % intervals and inside/outside.

A row is *inside* when the paper's number (or range) overlaps our 95 % interval: Wilson
intervals for rates, BCa bootstrap (paired by seed where two conditions are
compared) for means and differences. That rule is lenient where the interval is skewed: at
40/40 the Wilson interval is [91.2, 100] %, so 100 % counts as inside a paper range of
75–92.5 % though the point estimate is 7.5 points past it. A row is *strictly inside*
(`PaperRow.inside_strict`) when it is inside and, besides, the gap from our point estimate
to the paper's range is at most the interval's half-width, (high − low) / 2: the paper's
number lies within the symmetric interval around our estimate, so a skewed interval's long
tail no longer reaches it for us. For a symmetric interval the two rules agree; 40/40
against 75–92.5 % is outside under the strict one (gap 7.5 > half-width 4.4). Each row says
whether the number was a *fit target*
of the preset (`FIT_TARGETS`: what the `paper` preset's free parameters were chosen to
match) or a *prediction* (everything else, never used in the fit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from vlmsearch.study.stats import bca_mean_interval, wilson_interval

__all__ = ["FIT_TARGETS", "PaperRow", "paper_rows", "paper_table_lines"]

#: The §V-B numbers the fitted `paper` preset was fit to (docs/fit.md): the baselines'
#: convergence (three free parameters) and Spatial-EIG's VLM queries (the query policy,
#: issue 30); all others are predictions.
FIT_TARGETS = frozenset({"random converged", "coverage converged", "Spatial-EIG (1,0) VLM queries"})

_EIG = {
    "eig-1-0": "Spatial-EIG (1,0)",
    "eig-0.75-0.25": "EIG (.75,.25)",
    "eig-0.5-0.5": "Balanced (.5,.5)",
    "eig-0.25-0.75": "EIG (.25,.75)",
    "eig-0-1": "Pure-Identity (0,1)",
}


@dataclass(frozen=True)
class PaperRow:
    """One stated number: what, the paper's value or range, ours with its interval."""

    name: str
    paper_low: float
    paper_high: float
    ours: float
    ci_low: float
    ci_high: float
    pct: bool
    n: int

    @property
    def inside(self) -> bool | None:
        if not np.isfinite(self.ci_low) or not np.isfinite(self.ci_high):
            return None
        return self.ci_low <= self.paper_high and self.paper_low <= self.ci_high

    @property
    def gap(self) -> float:
        """How far our point estimate lies outside the paper's range (0 inside it)."""
        return max(0.0, self.paper_low - self.ours, self.ours - self.paper_high)

    @property
    def inside_strict(self) -> bool | None:
        """Inside, and the point estimate within the interval's half-width of the range."""
        inside = self.inside
        if inside is None or not np.isfinite(self.ours):
            return None
        return inside and self.gap <= (self.ci_high - self.ci_low) / 2

    @property
    def role(self) -> str:
        return "fit target" if self.name in FIT_TARGETS else "prediction"


def _rate_row(name: str, lo: float, hi: float, d: pd.DataFrame, col: str) -> PaperRow:
    k, n = int(d[col].astype(bool).sum()), len(d)
    a, b = wilson_interval(k, n)
    return PaperRow(name, lo, hi, k / n if n else float("nan"), a, b, True, n)


def paper_rows(trials: pd.DataFrame, *, seed: int = 0) -> list[PaperRow]:
    """The §V-B rows for the conditions present in `trials` (a search study's trials.csv)."""
    rng = np.random.default_rng(seed)
    by = {k: d for k, d in trials.groupby("condition", sort=False)}
    rows: list[PaperRow] = []
    if "random" in by:
        rows.append(_rate_row("random converged", 0.200, 0.200, by["random"], "converged"))
    if "coverage" in by:
        rows.append(_rate_row("coverage converged", 0.727, 0.727, by["coverage"], "converged"))
    for key, label in _EIG.items():
        if key in by:
            rows.append(_rate_row(f"{label} converged", 0.750, 0.925, by[key], "converged"))
    if "eig-0.5-0.5" in by:
        rows.append(
            _rate_row("Balanced (.5,.5) correct", 0.850, 0.850, by["eig-0.5-0.5"], "correct")
        )
    for key, label in _EIG.items():
        if key in by:
            d = by[key][by[key]["converged"].astype(bool)]
            rows.append(_rate_row(f"{label} accuracy among converged", 0.886, 0.971, d, "correct"))
    for key, label, cand, queries in (("eig-1-0", "Spatial-EIG (1,0)", 8.0, 16.2),
                                      ("eig-0-1", "Pure-Identity (0,1)", 6.0, 12.9)):  # fmt: skip
        if key not in by:
            continue
        for col, value, what in (
            ("candidates_discovered", cand, "candidates discovered"),
            ("vlm_queries", queries, "VLM queries"),
        ):
            x = by[key][col].to_numpy(float)
            a, b = bca_mean_interval(x, rng, n_resamples=4000)
            rows.append(PaperRow(f"{label} {what}", value, value, float(x.mean()), a, b, False,
                                 len(x)))  # fmt: skip
    if "random" in by and "eig-0.5-0.5" in by:
        pair = by["eig-0.5-0.5"].merge(by["random"], on="seed", suffixes=("_b", "_r"))
        diff = (
            pair["correct_b"].astype(float).to_numpy() - pair["correct_r"].astype(float).to_numpy()
        )
        a, b = bca_mean_interval(diff, rng, n_resamples=4000)
        rows.append(PaperRow("Balanced correct − Random converged (pp, paired)", 0.65, 0.65,
                             float(pair["correct_b"].astype(float).mean()
                                   - pair["converged_r"].astype(float).mean()),
                             a, b, True, len(pair)))  # fmt: skip
    return rows


def _pct(x: float, pct: bool) -> str:
    if not np.isfinite(x):
        return "—"
    return f"{100 * x:.1f} %" if pct else f"{x:.2f}"


def paper_table_lines(rows: Sequence[PaperRow]) -> list[str]:
    """Markdown: number | paper | ours [95 % CI] | n | inside? | strictly? | role."""
    out = [
        "| number (§V-B) | paper | ours [95 % CI] | n | inside? | strictly? | role |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = (
            _pct(r.paper_low, r.pct)
            if r.paper_low == r.paper_high
            else f"{_pct(r.paper_low, r.pct)}–{_pct(r.paper_high, r.pct)}"
        )
        verdict = {True: "inside", False: "**outside**", None: "—"}[r.inside]
        strict = {True: "yes", False: "**no**", None: "—"}[r.inside_strict]
        out.append(
            f"| {r.name} | {paper} | {_pct(r.ours, r.pct)} [{_pct(r.ci_low, r.pct)}, "
            f"{_pct(r.ci_high, r.pct)}] | {r.n} | {verdict} | {strict} | {r.role} |"
        )
    n_in = sum(1 for r in rows if r.inside)
    n_strict = sum(1 for r in rows if r.inside_strict)
    pred = [r for r in rows if r.role == "prediction"]
    out += [
        "",
        f"{n_in} of {len(rows)} numbers inside our 95 % interval ({n_strict} strictly); of "
        f"the {len(pred)} predictions (not fit), {sum(1 for r in pred if r.inside)} inside. "
        "A paper range counts as inside when it overlaps the interval, and strictly inside "
        "when, besides, our point estimate is within the interval's half-width of it.",
    ]
    return out
