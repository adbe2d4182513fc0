"""Metrics of the interface study's answer table, per condition × interface × attribute.

Each row holds accuracy, NLL, Brier, ECE, FCR@0.9 with coverage (`vlmsearch.study.metrics`)
and a 95 % percentile-bootstrap CI each; pooled rows (``attribute == "all"``) zero-pad
distributions to the largest K. Failed answers are excluded and counted in ``failures``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.study.interface_answers import stable_hash
from vlmsearch.study.metrics import bootstrap_ci, compute_metrics

__all__ = ["METRICS_COLUMNS", "METRIC_NAMES", "N_BOOT", "failed_answers", "summarize_answers"]

METRIC_NAMES: tuple[str, ...] = ("accuracy", "nll", "brier", "ece", "ece10", "fcr", "coverage")
METRICS_COLUMNS: tuple[str, ...] = (
    "condition",
    "interface",
    "attribute",
    *METRIC_NAMES,
    "n",
    "failures",
    "failure_rate",
    *(f"{m}_{end}" for m in METRIC_NAMES for end in ("lo", "hi")),
)
#: Bootstrap resamples of every CI.
N_BOOT = 1000


def failed_answers(answers: pd.DataFrame) -> pd.Series:
    """True for the rows of answers that failed (non-empty ``error``)."""
    return answers["error"].fillna("") != ""


def _padded(dists: Iterable[Sequence[float]], k: int) -> np.ndarray:
    rows = [list(d) for d in dists]
    out = np.zeros((len(rows), k))
    for i, d in enumerate(rows):
        out[i, : len(d)] = d
    return out


def _metric_row(
    condition: str,
    interface: str,
    attribute: str,
    group: pd.DataFrame,
    rng: np.random.Generator,
    n_boot: int,
) -> dict[str, Any]:
    failed = failed_answers(group)
    ok = group[~failed]
    k = max((len(d) for d in ok["distribution"]), default=2)
    probs = _padded(ok["distribution"], k)
    labels = ok["true_index"].to_numpy(dtype=np.int64)
    m = compute_metrics(probs, labels).as_dict()
    ci = bootstrap_ci(probs, labels, rng, n_boot=n_boot) if len(labels) else {}
    n_fail = int(failed.sum())
    row: dict[str, Any] = {
        "condition": condition,
        "interface": interface,
        "attribute": attribute,
        **{name: m[name] for name in METRIC_NAMES},
        "n": int(m["n"]),
        "failures": n_fail,
        "failure_rate": n_fail / len(group) if len(group) else float("nan"),
    }
    for name in METRIC_NAMES:
        lo, hi = ci.get(name, (float("nan"), float("nan")))
        row[f"{name}_lo"], row[f"{name}_hi"] = lo, hi
    return row


def summarize_answers(
    answers: pd.DataFrame, *, seed: int = 0, n_boot: int = N_BOOT
) -> pd.DataFrame:
    """Metrics per condition × interface × attribute, plus pooled rows ``attribute == "all"``.

    Failed answers are excluded from the metrics and counted in ``failures``; see the module
    docstring. The bootstrap of each row uses its own stream seeded by `seed` and the row's
    names, so a row's CI does not depend on which other rows exist.
    """
    rows = []
    for (cond, itf), grp in answers.groupby(["condition", "interface"], sort=False):
        attrs = list(dict.fromkeys(grp["attribute"]))
        for attr in [*attrs, "all"]:
            sub = grp if attr == "all" else grp[grp["attribute"] == attr]
            ss = np.random.SeedSequence(
                [int(seed), stable_hash(str(cond)), stable_hash(str(itf)), stable_hash(attr)]
            )
            rows.append(
                _metric_row(str(cond), str(itf), attr, sub, np.random.default_rng(ss), n_boot)
            )
    return pd.DataFrame(rows, columns=list(METRICS_COLUMNS))
