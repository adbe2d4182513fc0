"""The search study's tables: per-condition summary, Kaplan–Meier curves and paired tests.

`summarize` gives one row per condition (rates with Wilson intervals, means with BCa
intervals, the restricted mean time to resolution at T_max with its interval);
`survival_table` the Kaplan–Meier curve of each condition; `paired_tests` the McNemar and
Wilcoxon tests between conditions paired by seed, Holm-corrected within each outcome.
The statistics themselves are the pure functions of `vlmsearch.study.stats`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.study.conditions import Condition
from vlmsearch.study.interface_answers import stable_hash
from vlmsearch.study.stats import (
    bca_mean_interval,
    holm,
    kaplan_meier,
    mcnemar_exact,
    restricted_mean,
    time_to_resolution,
    wilcoxon_signed_rank,
    wilson_interval,
)
from vlmsearch.study.trial import FAILURE_CLASSES

__all__ = [
    "MEAN_COLUMNS",
    "PAIRED_COLUMNS",
    "RATE_COLUMNS",
    "SURVIVAL_COLUMNS",
    "beta_share",
    "comparison_pairs",
    "paired_tests",
    "summarize",
    "survival_table",
    "with_intervals",
]


#: summary.csv rate column → (trials.csv column it counts, rows it is taken over).
RATE_COLUMNS: dict[str, str] = {
    "converged_rate": "converged",
    "correct_rate": "correct",
    "accuracy_among_converged": "correct",
    **{f"rate_{fc}": fc for fc in FAILURE_CLASSES},
}
#: summary.csv mean column → trials.csv column it averages (BCa interval each).
MEAN_COLUMNS: dict[str, str] = {
    "mean_candidates_discovered": "candidates_discovered",
    "mean_vlm_queries": "vlm_queries",
    "mean_failed_queries": "failed_queries",
}
SURVIVAL_COLUMNS = (
    "condition",
    "time",
    "at_risk",
    "events",
    "survival",
    "survival_lo",
    "survival_hi",
)
PAIRED_COLUMNS = (
    "outcome",
    "family",
    "condition_a",
    "condition_b",
    "test",
    "n_pairs",
    "a_better",
    "b_better",
    "effect",
    "statistic",
    "p_value",
    "p_holm",
    "significant",
)
#: Bootstrap resamples of every BCa interval.
N_RESAMPLES = 2000


def _rng(seed: int, key: str, column: str) -> np.random.Generator:
    """One stream per (condition, column): an interval does not depend on the other rows."""
    return np.random.default_rng(
        np.random.SeedSequence([int(seed), stable_hash(key), stable_hash(column)])
    )


def _censored(d: pd.DataFrame, t_max: int) -> tuple[np.ndarray, np.ndarray]:
    """(time, observed): the step of convergence, or T_max (censored) for the others."""
    conv = d["converged"].astype(bool).to_numpy()
    return time_to_resolution(d["steps"].to_numpy(float), conv, float(t_max)), conv


def summarize(
    trials: pd.DataFrame, conditions: Sequence[Condition], t_max: int, *, seed: int = 0
) -> pd.DataFrame:
    """One row per condition; the columns are documented in docs/studies/search.md.

    Every rate has Wilson 95 % bounds (``<rate>_lo``/``_hi``), every mean a BCa bootstrap
    interval, and the time to resolution is the restricted mean at T_max of the
    Kaplan–Meier curve (non-converged trials censored at T_max) with its Greenwood interval
    (``time_ci_low``/``time_ci_high``) and the Kaplan–Meier median.
    """
    rows = []
    for cond in conditions:
        d = trials[trials["condition"] == cond.key]
        n = len(d)
        if n == 0:
            continue
        conv = d["converged"].astype(bool)
        time, observed = _censored(d, t_max)
        km = kaplan_meier(time, observed)
        rmst, rlo, rhi = restricted_mean(km, t_max)
        share = beta_share(cond)
        row: dict[str, Any] = {
            "condition": cond.key,
            "label": cond.label,
            "planner": cond.planner,
            "beta_share": float("nan") if share is None else share,
            "n_trials": n,
        }
        for col, source in RATE_COLUMNS.items():
            sub = d[conv] if col == "accuracy_among_converged" else d
            hits = (
                sub[source].astype(bool)
                if source in ("converged", "correct")
                else sub["failure_class"] == source
            )
            k, m = int(hits.sum()), len(sub)
            row[col] = k / m if m else float("nan")
            row[f"{col}_lo"], row[f"{col}_hi"] = wilson_interval(k, m)
        row["n_converged"] = int(conv.sum())
        row.update(
            {
                "mean_time": rmst,
                "time_ci_low": rlo,
                "time_ci_high": rhi,
                "median_time": km.median,
                "time_restricted_at": int(t_max),
            }
        )
        for col, source in MEAN_COLUMNS.items():
            v = d[source].to_numpy(float)
            row[col] = float(v.mean())
            row[f"{col}_lo"], row[f"{col}_hi"] = bca_mean_interval(
                v, _rng(seed, cond.key, col), n_resamples=N_RESAMPLES
            )
        row.update(
            {
                "plan_ms_median": d["plan_ms_median"].median(),
                "total_vlm_requests": int(d["vlm_requests"].sum()),
                "total_prompt_tokens": int(d["prompt_tokens"].sum()),
                "total_completion_tokens": int(d["completion_tokens"].sum()),
            }
        )
        rows.append(row)
    return pd.DataFrame(rows)


def with_intervals(columns: Sequence[str], summary: pd.DataFrame) -> list[str]:
    """`columns` of a `summarize` table, each followed by its interval's columns: ``_lo`` /
    ``_hi`` where it has them, the restricted mean's ``time_ci_low``, ``time_ci_high`` and
    ``time_restricted_at`` after ``mean_time`` (what a table built from summary.csv keeps)."""
    out: list[str] = []
    for col in columns:
        out.append(col)
        if f"{col}_lo" in summary:
            out += [f"{col}_lo", f"{col}_hi"]
        elif col == "mean_time":
            out += ["time_ci_low", "time_ci_high", "time_restricted_at"]
    return out


def survival_table(
    trials: pd.DataFrame, conditions: Sequence[Condition], t_max: int
) -> pd.DataFrame:
    """survival.csv: each condition's Kaplan–Meier curve, one row per event time.

    Each curve starts with a row at time 0 (survival 1) and ends with a row at T_max, so a
    step plot of the rows is the whole curve on [0, T_max].
    """
    rows: list[dict[str, Any]] = []
    for cond in conditions:
        d = trials[trials["condition"] == cond.key]
        if d.empty:
            continue
        km = kaplan_meier(*_censored(d, t_max))
        start = (cond.key, 0, len(d), 0, 1.0, 1.0, 1.0)
        rows.append(dict(zip(SURVIVAL_COLUMNS, start, strict=True)))
        for i in range(km.time.size):
            rows.append(
                dict(
                    zip(
                        SURVIVAL_COLUMNS,
                        (
                            cond.key,
                            int(km.time[i]),
                            int(km.at_risk[i]),
                            int(km.events[i]),
                            float(km.survival[i]),
                            float(km.low[i]),
                            float(km.high[i]),
                        ),
                        strict=True,
                    )
                )
            )
        if not km.time.size or km.time[-1] < t_max:
            last = rows[-1]
            at_risk = int((~d["converged"].astype(bool)).sum())
            rows.append({**last, "time": int(t_max), "at_risk": at_risk, "events": 0})
    return pd.DataFrame(rows, columns=list(SURVIVAL_COLUMNS))


def beta_share(cond: Condition) -> float | None:
    """β/(α+β) of an EIG condition (its semantic weight), None for any other planner."""
    if cond.planner != "eig":
        return None
    p = cond.planner_params()
    total = float(p["alpha"]) + float(p["beta"])
    return float(p["beta"]) / total if total > 0 else None


def comparison_pairs(conditions: Sequence[Condition]) -> list[tuple[str, Condition, Condition]]:
    """(family, a, b): every EIG weighting vs Random and vs Coverage, and adjacent weightings.

    Adjacent means neighbours in the order of increasing β share; b is the weighting with the
    larger β share. Baselines present in `conditions` only.
    """
    eig = sorted(
        (c for c in conditions if beta_share(c) is not None), key=lambda c: beta_share(c) or 0.0
    )
    out: list[tuple[str, Condition, Condition]] = []
    for base in (c for c in conditions if c.planner in ("random", "coverage")):
        out += [(f"vs {base.label}", base, c) for c in eig]
    out += [("adjacent β", a, b) for a, b in itertools.pairwise(eig)]
    return out


def paired_tests(
    trials: pd.DataFrame, conditions: Sequence[Condition], t_max: int, *, alpha: float = 0.05
) -> pd.DataFrame:
    """paired_tests.csv: converged and correct (exact McNemar), time (Wilcoxon), per pair.

    Trials are paired by seed. Holm's correction runs within each outcome over all the
    pairs of `comparison_pairs`; ``significant`` is ``p_holm < alpha``.
    """
    by = {k: d.set_index("seed") for k, d in trials.groupby("condition", sort=False)}
    rows: list[dict[str, Any]] = []
    for outcome in ("converged", "correct", "time"):
        block: list[dict[str, Any]] = []
        for family, a, b in comparison_pairs(conditions):
            if a.key not in by or b.key not in by:
                continue
            da, db = by[a.key], by[b.key]
            seeds = da.index.intersection(db.index)
            if not len(seeds):
                continue
            da, db = da.loc[seeds], db.loc[seeds]
            if outcome == "time":
                res = wilcoxon_signed_rank(_censored(da, t_max)[0], _censored(db, t_max)[0])
            else:
                res = mcnemar_exact(
                    da[outcome].to_numpy(dtype=bool), db[outcome].to_numpy(dtype=bool)
                )
            block.append(
                {
                    "outcome": outcome,
                    "family": family,
                    "condition_a": a.key,
                    "condition_b": b.key,
                    "test": res.test,
                    "n_pairs": res.n_pairs,
                    "a_better": res.a_better,
                    "b_better": res.b_better,
                    "effect": res.effect,
                    "statistic": res.statistic,
                    "p_value": res.p,
                }
            )
        adjusted = holm([r["p_value"] for r in block])
        for r, p in zip(block, adjusted, strict=True):
            r["p_holm"] = float(p)
            r["significant"] = bool(p < alpha)
        rows += block
    return pd.DataFrame(rows, columns=list(PAIRED_COLUMNS))
