"""Uncertainty-quality metrics of the interface study (DESIGN §5), pinned here.

For n answers with predicted distributions P (n, K) and true labels y (n,):

- accuracy: mean of [argmax_k P_ik == y_i] (ties go to the lowest index);
- NLL: mean of -ln max(P_{i,y_i}, 1e-6)  (natural log, nats);
- Brier: mean of sum_k (P_ik - [k == y_i])^2  (multi-class sum, range [0, 2]);
- ECE: top-label expected calibration error with equal-width confidence bins
  on [0, 1] — bins [lo, hi), the last one closed — of sum_b (n_b / n) *
  |acc_b - conf_b|, where conf_i = max_k P_ik (15 bins; `ece10` uses 10);
- FCR@0.9: share of wrong answers among those with conf_i >= 0.9, reported
  with its coverage (share of answers that confident); FCR is NaN when the
  coverage is 0.

`bootstrap_ci` gives percentile-bootstrap intervals for all of them at once,
vectorized over resamples.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "NLL_FLOOR",
    "MetricSet",
    "bootstrap_ci",
    "brier",
    "compute_metrics",
    "ece",
    "false_confidence",
    "nll",
    "per_answer_terms",
]

NLL_FLOOR = 1e-6
FCR_THRESHOLD = 0.9


def _check(probs: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(probs, dtype=float)
    y = np.asarray(labels, dtype=np.int64)
    if p.ndim != 2 or y.ndim != 1 or p.shape[0] != y.shape[0]:
        raise ValueError("probs must be (n, K) and labels (n,)")
    if y.size and (y.min() < 0 or y.max() >= p.shape[1]):
        raise ValueError("labels out of range")
    return p, y


def nll(probs: np.ndarray, labels: np.ndarray) -> float:
    p, y = _check(probs, labels)
    return float(np.mean(-np.log(np.maximum(p[np.arange(len(y)), y], NLL_FLOOR))))


def brier(probs: np.ndarray, labels: np.ndarray) -> float:
    p, y = _check(probs, labels)
    onehot = np.zeros_like(p)
    onehot[np.arange(len(y)), y] = 1.0
    return float(np.mean(np.sum((p - onehot) ** 2, axis=1)))


def _bin_index(conf: np.ndarray, n_bins: int) -> np.ndarray:
    """Equal-width bins [lo, hi) on [0, 1], the last bin closed (conf == 1 goes there)."""
    return np.minimum((conf * n_bins).astype(np.int64), n_bins - 1)


def ece(probs: np.ndarray, labels: np.ndarray, n_bins: int = 15) -> float:
    p, y = _check(probs, labels)
    conf = p.max(axis=1)
    correct = (p.argmax(axis=1) == y).astype(float)
    idx = _bin_index(conf, n_bins)
    gap = np.bincount(idx, weights=correct - conf, minlength=n_bins)
    return float(np.abs(gap).sum() / len(y))


def false_confidence(
    probs: np.ndarray, labels: np.ndarray, threshold: float = FCR_THRESHOLD
) -> tuple[float, float]:
    """(FCR, coverage): wrong share among answers with top confidence >= threshold."""
    p, y = _check(probs, labels)
    confident = p.max(axis=1) >= threshold
    coverage = float(confident.mean()) if len(y) else 0.0
    if not confident.any():
        return float("nan"), coverage
    wrong = p.argmax(axis=1) != y
    return float(wrong[confident].mean()), coverage


@dataclass(frozen=True)
class MetricSet:
    accuracy: float
    nll: float
    brier: float
    ece: float
    ece10: float
    fcr: float
    coverage: float
    n: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def compute_metrics(probs: np.ndarray, labels: np.ndarray) -> MetricSet:
    """All metrics of DESIGN §5 for one set of answers."""
    p, y = _check(probs, labels)
    if len(y) == 0:
        nan = float("nan")
        return MetricSet(nan, nan, nan, nan, nan, nan, 0.0, 0)
    fcr, coverage = false_confidence(p, y)
    return MetricSet(
        accuracy=float(np.mean(p.argmax(axis=1) == y)),
        nll=nll(p, y),
        brier=brier(p, y),
        ece=ece(p, y, 15),
        ece10=ece(p, y, 10),
        fcr=fcr,
        coverage=coverage,
        n=len(y),
    )


def per_answer_terms(probs: np.ndarray, labels: np.ndarray) -> dict[str, np.ndarray]:
    """Per-answer quantities every metric is a function of (for the vectorized bootstrap)."""
    p, y = _check(probs, labels)
    n = len(y)
    conf = p.max(axis=1)
    correct = (p.argmax(axis=1) == y).astype(float)
    onehot = np.zeros_like(p)
    onehot[np.arange(n), y] = 1.0
    return {
        "correct": correct,
        "conf": conf,
        "nll": -np.log(np.maximum(p[np.arange(n), y], NLL_FLOOR)),
        "brier": np.sum((p - onehot) ** 2, axis=1),
    }


def _resampled_ece(terms: dict[str, np.ndarray], idx: np.ndarray, n_bins: int) -> np.ndarray:
    b, n = idx.shape
    bins = _bin_index(terms["conf"], n_bins)[idx] + n_bins * np.arange(b)[:, None]
    gap = np.bincount(
        bins.ravel(), weights=(terms["correct"] - terms["conf"])[idx].ravel(), minlength=b * n_bins
    )
    return np.abs(gap.reshape(b, n_bins)).sum(axis=1) / n


def bootstrap_ci(
    probs: np.ndarray,
    labels: np.ndarray,
    rng: np.random.Generator,
    *,
    n_boot: int = 1000,
    level: float = 0.95,
) -> dict[str, tuple[float, float]]:
    """Percentile-bootstrap CIs (resampling answers) of every metric of `compute_metrics`."""
    terms = per_answer_terms(probs, labels)
    n = len(labels)
    if n == 0:
        return {}
    idx = rng.integers(0, n, size=(n_boot, n))
    conf = terms["conf"][idx]
    wrong = 1.0 - terms["correct"][idx]
    confident = conf >= FCR_THRESHOLD
    n_conf = confident.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        fcr = np.where(n_conf > 0, (wrong * confident).sum(axis=1) / n_conf, np.nan)
    stats: dict[str, np.ndarray] = {
        "accuracy": terms["correct"][idx].mean(axis=1),
        "nll": terms["nll"][idx].mean(axis=1),
        "brier": terms["brier"][idx].mean(axis=1),
        "ece": _resampled_ece(terms, idx, 15),
        "ece10": _resampled_ece(terms, idx, 10),
        "fcr": fcr,
        "coverage": confident.mean(axis=1),
    }
    lo, hi = (1 - level) / 2 * 100, (1 + level) / 2 * 100
    out: dict[str, tuple[float, float]] = {}
    for k, v in stats.items():
        v = v[np.isfinite(v)]
        out[k] = (
            (float(np.percentile(v, lo)), float(np.percentile(v, hi)))
            if v.size
            else (
                float("nan"),
                float("nan"),
            )
        )
    return out
