"""Spatial expected information gain of a path (paper eq. 13 and 16), in bits.

Two estimators of I_sp(τ) = H^sp_t − E[H^sp_{t+H} | τ]:

* `spatial_eig_mc` — the paper's Monte Carlo rollouts (eq. 16): sample K maps from the
  belief, simulate the sensor along τ, run the Bayes updates, average the posterior entropy.
* `spatial_eig_exact` — the exact expectation. Cells are independent and each look is an
  independent detection trial, so the expectation factorizes over cells and depends only on
  how many times k_c the path sees each cell: I_sp = Σ_c [h(p_c) − E_{k_c}(p_c)], with E_k
  the expected entropy after k looks (`belief.spatial.expected_entropy_after_looks`). This is
  the planner's default; `spatial_marginal_table` turns it into per-look marginal gains.

On a known map (a `world.visibility.Visibility` table) a look counts only at the cells the
pose sees in line of sight; the factorization is unchanged (walls have p = 0).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlmsearch.belief.spatial import (
    bernoulli_update,
    binary_entropy,
    expected_entropy_after_looks,
    expected_entropy_table,
)
from vlmsearch.errors import ConfigError
from vlmsearch.world.sensor import footprint_offsets
from vlmsearch.world.visibility import Visibility

__all__ = [
    "spatial_marginal_table",
]


def look_counts(
    path: ArrayLike, shape: tuple[int, int], radius: int, visibility: Visibility | None = None
) -> NDArray[np.int64]:
    """(W, H) count of the steps of `path` ((T, 2) cells, start excluded) that see each cell.

    With `visibility` (`world.visibility.visibility(plan, radius)`, a known map) a step sees
    only the cells in its line of sight (`Visibility.cells`); None: the open grid, the
    footprint clipped to the grid.
    """
    pts = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    counts = np.zeros(shape, dtype=np.int64)
    if visibility is not None:
        if visibility.radius != radius or visibility.plan.shape != tuple(shape):
            raise ConfigError("the visibility table is for another radius or map")
        for pos in pts:
            cells = visibility.cells((int(pos[0]), int(pos[1])))
            counts[cells[:, 0], cells[:, 1]] += 1
        return counts
    cells = (pts[:, None, :] + footprint_offsets(radius)[None]).reshape(-1, 2)
    ok = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < shape[1])
    )
    np.add.at(counts, (cells[ok, 0], cells[ok, 1]), 1)
    return counts


def spatial_eig_exact(
    p: ArrayLike,
    path: ArrayLike,
    radius: int,
    p_detect: float,
    p_false_alarm: float,
    visibility: Visibility | None = None,
) -> float:
    """Exact eq. 13: Σ_c [h(p_c) − E_{k_c}(p_c)] with k_c = `look_counts` of the path, bits
    (with `visibility`, on a known map: only the looks in line of sight count)."""
    p_arr = np.asarray(p, dtype=np.float64)
    k = look_counts(path, p_arr.shape, radius, visibility)
    seen = k > 0
    before = binary_entropy(p_arr[seen])
    after = expected_entropy_after_looks(p_arr[seen], k[seen], p_detect, p_false_alarm)
    return float((before - after).sum())


def spatial_eig_mc(
    p: ArrayLike,
    path: ArrayLike,
    radius: int,
    p_detect: float,
    p_false_alarm: float,
    n_samples: int,
    rng: np.random.Generator,
) -> tuple[float, float]:
    """Eq. 16 Monte Carlo estimate of I_sp and its standard error, bits.

    Draws `n_samples` maps M^(k) ~ p(M | Z), simulates the detections every step of `path`
    would produce (p_d on occupied cells, p_fa on empty ones, footprint clipped to the grid),
    applies the Bayes update of eq. 3–5 step by step and averages the posterior entropy.
    """
    p_arr = np.asarray(p, dtype=np.float64)
    w, h = p_arr.shape
    maps = rng.random((n_samples, w, h)) < p_arr
    post = np.broadcast_to(p_arr, maps.shape).copy()
    offsets = footprint_offsets(radius)
    for pos in np.asarray(path, dtype=np.int64).reshape(-1, 2):
        cells = offsets + pos
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        x, y = cells[ok, 0], cells[ok, 1]
        occ = maps[:, x, y]
        u = rng.random(occ.shape)
        det = np.where(occ, u < p_detect, u < p_false_alarm)
        post[:, x, y] = bernoulli_update(post[:, x, y], det, p_detect, p_false_alarm)
    h_after = binary_entropy(post).reshape(n_samples, -1).sum(axis=1)
    gain = float(binary_entropy(p_arr).sum()) - h_after
    return float(gain.mean()), float(gain.std(ddof=1) / np.sqrt(n_samples))


def spatial_marginal_table(
    p: ArrayLike, horizon: int, p_detect: float, p_false_alarm: float
) -> NDArray[np.float64]:
    """Δ[n, ...] = E_n(p) − E_{n+1}(p), the expected gain of the (n+1)-th look, n = 0..H−1.

    Shape (H, *p.shape). Summing Δ[0..k−1] gives h(p) − E_k(p), the exact per-cell term of
    eq. 13; cells with p = 0 (outside the grid, by padding) contribute exactly 0.
    """
    table = expected_entropy_table(p, horizon, p_detect, p_false_alarm)
    return table[:-1] - table[1:]
