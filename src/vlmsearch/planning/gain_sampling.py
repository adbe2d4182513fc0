"""The sampling machinery of the semantic gain tables (`planning.semantic_gain`).

Common random numbers shared by every candidate, path and step of one planner; the
log-odds histograms hypothetical odds samples are compressed into; the answer increments
of a look given its quality quantile; and binomial thinning from answers to query
opportunities (one count, or near and far counts under distance blur).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlmsearch.belief.identity import EPS_MU
from vlmsearch.numerics import fdot

__all__ = [
    "N_ODDS_BINS",
    "CommonRandomNumbers",
    "OddsHistogram",
    "binomial_thinning",
    "binomial_thinning_2d",
    "histogram_odds",
    "increments",
]

FloatArray = NDArray[np.float64]


@lru_cache(maxsize=64)
def _thinning_matrix(k_max: int, p_detect: float) -> FloatArray:
    """W[m, k] = Bin(k; m, p_d) for m, k = 0..k_max (0 where k > m), read-only."""
    m = np.arange(k_max + 1)[:, None]
    k = np.arange(k_max + 1)[None, :]
    comb = np.array(
        [[math.comb(int(a), int(b)) for b in range(k_max + 1)] for a in range(k_max + 1)]
    )
    with np.errstate(invalid="ignore"):
        w = comb * p_detect**k * (1.0 - p_detect) ** np.maximum(m - k, 0)
    w = np.where(k <= m, w, 0.0)
    w.flags.writeable = False
    return w


def binomial_thinning(g: ArrayLike, p_detect: float) -> FloatArray:
    """G[..., m] = Σ_k Bin(k; m, p_d) g[..., k] for m = 0..K: gains per query *opportunity*."""
    g_arr = np.asarray(g, dtype=np.float64)
    w = _thinning_matrix(g_arr.shape[-1] - 1, float(p_detect))
    return fdot(g_arr[..., None, :], w)  # fixed-order sum over k, no BLAS (`numerics`)


def binomial_thinning_2d(g: ArrayLike, p_detect: float) -> FloatArray:
    """G[..., m_n, m_f] = Σ Bin(k_n; m_n, p_d) Bin(k_f; m_f, p_d) g[..., k_n, k_f] (near, far)."""
    once = binomial_thinning(g, p_detect)  # along the far axis
    return binomial_thinning(np.swapaxes(once, -1, -2), p_detect).swapaxes(-1, -2)


#: Log-odds grid the hypothetical odds samples are histogrammed on: [ln EPS_MU, −ln EPS_MU]
#: in `N_ODDS_BINS` bins (width ≈ 0.29 nats). Each bin keeps its total weight and the weighted
#: means of o and o ln o, so the expected entropy costs one evaluation per bin per step,
#: whatever the number of samples.
N_ODDS_BINS = 96
_LO_MIN = math.log(EPS_MU / (1.0 - EPS_MU))
_LO_WIDTH = -2.0 * _LO_MIN / N_ODDS_BINS


@dataclass(frozen=True)
class CommonRandomNumbers:
    """Latin-hypercube uniforms shared by every candidate, path and step of one planner.

    quality (S, K): the quality quantile of each of K future looks (shared by the attributes
    of one view); answer (S, K, A): which representative answer each look returns per
    attribute; truth (S, A) and combo (S,): true values when they are sampled, not enumerated.
    """

    truth: FloatArray
    quality: FloatArray
    answer: FloatArray
    combo: FloatArray

    @classmethod
    def draw(
        cls, rng: np.random.Generator, n_samples: int, k_max: int, n_attributes: int
    ) -> CommonRandomNumbers:
        def lhs(*shape: int) -> FloatArray:
            u = rng.random((n_samples, *shape))
            ranks = np.argsort(rng.random((n_samples, *shape)), axis=0)
            return (ranks + u) / n_samples

        return cls(lhs(n_attributes), lhs(k_max), lhs(k_max, n_attributes), lhs())


@dataclass(frozen=True)
class OddsHistogram:
    """Weighted hypothetical odds after 0..k_max answers, binned on a log-odds grid.

    weight, odds, olo: (J, columns + 1, bins) — bin probability, and the weighted mean of o and
    of o ln o within the bin (1 and 0 where the bin is empty).
    """

    weight: FloatArray
    odds: FloatArray
    olo: FloatArray


def histogram_odds(odds: FloatArray, weights: FloatArray) -> OddsHistogram:
    """Compress odds samples (J, M, K1) with weights (J, M) (rows summing to 1)."""
    j, _, k1 = odds.shape
    lo = np.log(odds)
    idx = np.clip(((lo - _LO_MIN) / _LO_WIDTH).astype(np.int64), 0, N_ODDS_BINS - 1)
    flat = (np.arange(j)[:, None, None] * k1 + np.arange(k1)[None, None, :]) * N_ODDS_BINS + idx
    w = np.broadcast_to(weights[:, :, None], odds.shape)
    size = j * k1 * N_ODDS_BINS
    tot = np.bincount(flat.ravel(), w.ravel(), size)
    so = np.bincount(flat.ravel(), (w * odds).ravel(), size)
    sy = np.bincount(flat.ravel(), (w * odds * lo).ravel(), size)
    full = tot > 0
    safe = np.where(full, tot, 1.0)
    shape = (j, k1, N_ODDS_BINS)
    # empty bins hold odds 1 (o ln o = 0): any finite stand-in, their weight is 0
    odds_mean = np.where(full, so / safe, 1.0)
    return OddsHistogram(
        tot.astype(np.float64).reshape(shape), odds_mean.reshape(shape), (sy / safe).reshape(shape)
    )


def increments(
    wlogq: FloatArray, cum_bins: FloatArray, answer: NDArray[np.int64], quality: FloatArray
) -> FloatArray:
    """w_b · ln q of each look's answer for every true value v: (S, K looks, K_true, K_values).

    The bin b of a look is where its quality quantile falls in the cumulative bin
    probabilities; `answer` (S, K) picks the representative answer per look.
    """
    n_bins, k_true = wlogq.shape[0], wlogq.shape[1]
    b = np.minimum(np.searchsorted(cum_bins, quality, side="right"), n_bins - 1)
    return wlogq[b[:, :, None], np.arange(k_true)[None, None, :], answer[:, :, None]]
