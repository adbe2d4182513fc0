"""Spatial belief: independent Bernoulli occupancy of grid cells (paper §III-A, eq. 3–5).

Pure functions do the maths (entropy in bits, Bayes update from a detection model,
exact expected entropy after k looks); `SpatialBelief` is a thin holder of the map.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import entr

from vlmsearch.belief.errors import BeliefError
from vlmsearch.errors import ConfigError

__all__: list[str] = []

_LN2 = math.log(2.0)

FloatArray = NDArray[np.float64]


def binary_entropy(p: ArrayLike) -> FloatArray:
    """Binary entropy h(p) = −p log2 p − (1−p) log2(1−p) in **bits**, elementwise (§III-A).

    Safe at the ends: h(0) = h(1) = 0 (0·log 0 = 0). Values outside [0, 1] give −inf;
    callers hold probabilities, so this is not checked on the hot path.
    """
    p = np.asarray(p, dtype=np.float64)
    return (entr(p) + entr(1.0 - p)) / _LN2


def _check_sensor(p_d: float, p_fa: float) -> None:
    if not (0.0 <= p_fa < p_d <= 1.0):
        raise ConfigError(
            f"detection model needs 0 <= p_false_alarm < p_detect <= 1, got p_d={p_d}, p_fa={p_fa}"
        )


def bernoulli_update(p: ArrayLike, detected: ArrayLike, p_d: float, p_fa: float) -> FloatArray:
    """Bayes update of cell occupancy from one look (independent cells, eq. 3–5).

    The detection model is P(detect | M_i=1) = p_d and P(detect | M_i=0) = p_fa, so

        p' = p·p_d / (p·p_d + (1−p)·p_fa)                 after a detection,
        p' = p·(1−p_d) / (p·(1−p_d) + (1−p)·(1−p_fa))     after a non-detection.

    `p` and `detected` broadcast together. An observation impossible under the model
    (zero evidence, e.g. a detection with p = 0 and p_fa = 0) leaves p unchanged
    rather than producing NaN.
    """
    p = np.asarray(p, dtype=np.float64)
    det = np.asarray(detected, dtype=bool)
    like1 = np.where(det, p_d, 1.0 - p_d)
    like0 = np.where(det, p_fa, 1.0 - p_fa)
    num = p * like1
    den = num + (1.0 - p) * like0
    safe = den > 0.0
    return np.where(safe, num / np.where(safe, den, 1.0), p)


@lru_cache(maxsize=8)
def _binomial_table(k_max: int) -> FloatArray:
    """C(k, d) for 0 <= d, k <= k_max as exact floats (zero where d > k)."""
    table = np.zeros((k_max + 1, k_max + 1), dtype=np.float64)
    for n in range(k_max + 1):
        for r in range(n + 1):
            table[n, r] = math.comb(n, r)
    table.flags.writeable = False
    return table


def expected_entropy_after_looks(p: ArrayLike, k: ArrayLike, p_d: float, p_fa: float) -> FloatArray:
    """Exact E[h(p')] in bits after k independent looks at a cell with occupancy p (eq. 13).

    With d detections out of k looks, let a_d = p·p_d^d (1−p_d)^(k−d) and
    b_d = (1−p)·p_fa^d (1−p_fa)^(k−d). Then P(d) = C(k, d)(a_d + b_d) and the posterior is
    p'_d = a_d / (a_d + b_d), so

        E[h(p')] = Σ_d C(k, d) [(a_d + b_d) log2(a_d + b_d) − a_d log2 a_d − b_d log2 b_d],

    a sum of k+1 terms instead of 2^k detection sequences. `p` and `k` (non-negative
    integers, any shape) broadcast together; k = 0 gives h(p). Because cells are
    independent, the expected spatial entropy after a path is the sum of this over the
    cells with k = the number of times the path sees each cell.
    """
    p = np.asarray(p, dtype=np.float64)
    k_arr = np.asarray(k)
    integral = np.issubdtype(k_arr.dtype, np.integer) or np.all(np.mod(k_arr, 1) == 0)
    if k_arr.size and not integral:
        raise BeliefError("look counts k must be integers")
    k_arr = k_arr.astype(np.int64)
    if k_arr.size and k_arr.min() < 0:
        raise BeliefError("look counts k must be non-negative")
    shape = np.broadcast_shapes(p.shape, k_arr.shape)
    k_max = int(k_arr.max()) if k_arr.size else 0
    if (k_max + 1) * p.size < math.prod(shape):
        # Many counts per probability (e.g. (P, W, H) path counts against one (W, H) map):
        # tabulate E[h] for k = 0..k_max once per cell, then look the counts up.
        ks = np.arange(k_max + 1).reshape((-1,) + (1,) * p.ndim)
        pb, kb = np.broadcast_arrays(p[None, ...], ks)
        table = _expected_entropy_direct(pb, kb, k_max, p_d, p_fa)
        table = table.reshape((k_max + 1,) + (1,) * (len(shape) - p.ndim) + p.shape)
        idx = np.broadcast_to(k_arr, shape)[None, ...]
        return np.take_along_axis(table, idx, axis=0)[0]
    pb, kb = np.broadcast_arrays(p, k_arr)
    return _expected_entropy_direct(pb, kb, k_max, p_d, p_fa)


def _expected_entropy_direct(
    p: FloatArray, k_arr: NDArray[np.int64], k_max: int, p_d: float, p_fa: float
) -> FloatArray:
    """The sum over d of `expected_entropy_after_looks` for same-shape p and k."""
    d = np.arange(k_max + 1, dtype=np.int64).reshape((-1,) + (1,) * p.ndim)
    valid = d <= k_arr
    miss = np.where(valid, k_arr - d, 0)
    comb = _binomial_table(k_max)[k_arr, np.minimum(d, k_max)]
    comb = np.where(valid, comb, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = p * np.power(p_d, d) * np.power(1.0 - p_d, miss)
        b = (1.0 - p) * np.power(p_fa, d) * np.power(1.0 - p_fa, miss)
    a = np.where(valid, a, 0.0)
    b = np.where(valid, b, 0.0)
    terms = comb * (entr(a) + entr(b) - entr(a + b))
    return terms.sum(axis=0) / _LN2


def expected_entropy_table(p: ArrayLike, k_max: int, p_d: float, p_fa: float) -> FloatArray:
    """Table T[k, ...] = E[h(p')] after k = 0..k_max looks, for every cell of `p` (eq. 13).

    Shape (k_max + 1, *p.shape). A planner gathers T[count[x, y], x, y] per path; the spatial
    EIG of the path is Σ_cells (T[0] − T[count]).
    """
    if k_max < 0:
        raise BeliefError("k_max must be >= 0")
    p = np.asarray(p, dtype=np.float64)
    ks = np.arange(k_max + 1).reshape((-1,) + (1,) * p.ndim)
    return expected_entropy_after_looks(p[None, ...], ks, p_d, p_fa)


class SpatialBelief:
    """Occupancy belief p[x, y] = P(M_(x,y) = 1 | Z^sp_1:t) over a W×H grid (§III-A).

    Parameters
    ----------
    shape:
        Grid size (W, H); the map is indexed ``p[x, y]``.
    n_candidates:
        Known number of candidates N; the default prior is N / N_g in every cell.
    p_detect, p_false_alarm:
        Detection model P(detect | occupied) and P(detect | empty), 0 <= p_fa < p_d <= 1.
    prior:
        Optional (W, H) prior map in [0, 1] replacing the uniform N / N_g.

    Entropies are in bits.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        n_candidates: int,
        p_detect: float,
        p_false_alarm: float,
        prior: ArrayLike | None = None,
    ) -> None:
        try:
            w, h = (int(s) for s in shape)
        except (TypeError, ValueError):
            raise ConfigError(f"grid shape must be (W, H), got {shape!r}") from None
        if w < 1 or h < 1:
            raise ConfigError(f"grid shape must be positive, got {(w, h)}")
        n_cells = w * h
        if not (0 <= int(n_candidates) <= n_cells):
            raise ConfigError(f"n_candidates must be in [0, {n_cells}], got {n_candidates}")
        _check_sensor(float(p_detect), float(p_false_alarm))
        self.shape: tuple[int, int] = (w, h)
        self.n_candidates = int(n_candidates)
        self.p_detect = float(p_detect)
        self.p_false_alarm = float(p_false_alarm)
        if prior is None:
            self._p = np.full((w, h), self.n_candidates / n_cells, dtype=np.float64)
        else:
            arr = np.array(prior, dtype=np.float64)
            if arr.shape != (w, h):
                raise ConfigError(f"prior must have shape {(w, h)}, got {arr.shape}")
            if not np.all(np.isfinite(arr)) or arr.min() < 0.0 or arr.max() > 1.0:
                raise ConfigError("prior probabilities must be finite and in [0, 1]")
            self._p = arr

    # -- state -----------------------------------------------------------------------------

    @property
    def probabilities(self) -> FloatArray:
        """Read-only view of the (W, H) occupancy map, indexed ``[x, y]``."""
        view = self._p.view()
        view.flags.writeable = False
        return view

    @property
    def p(self) -> FloatArray:
        """Alias of `probabilities` (the paper's p_i)."""
        return self.probabilities

    def copy(self) -> SpatialBelief:
        """An independent copy (the map array is copied)."""
        new = SpatialBelief.__new__(SpatialBelief)
        new.shape = self.shape
        new.n_candidates = self.n_candidates
        new.p_detect = self.p_detect
        new.p_false_alarm = self.p_false_alarm
        new._p = self._p.copy()
        return new

    # -- updates ---------------------------------------------------------------------------

    def _check_cells(self, cells: ArrayLike) -> NDArray[np.int64]:
        arr = np.asarray(cells)
        if arr.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise BeliefError(f"cells must be an (M, 2) array of (x, y), got shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.integer):
            raise BeliefError("cells must hold integer (x, y) coordinates")
        arr = arr.astype(np.int64)
        w, h = self.shape
        if arr.min() < 0 or arr[:, 0].max() >= w or arr[:, 1].max() >= h:
            raise BeliefError(f"cells outside the {w}x{h} grid")
        return arr

    def update(self, cells: ArrayLike, detected: ArrayLike) -> None:
        """Fuse one look at each of `cells` ((M, 2) of (x, y)) with outcomes `detected` (M,).

        A cell may appear at most once per call (one look per step); see `bernoulli_update`.
        """
        xy = self._check_cells(cells)
        det = np.asarray(detected)
        if det.shape != (xy.shape[0],):
            raise BeliefError(
                f"detected must have shape ({xy.shape[0]},) to match cells, got {det.shape}"
            )
        if det.size and det.dtype != np.bool_:
            if not np.all((det == 0) | (det == 1)):
                raise BeliefError("detected must be boolean")
            det = det.astype(bool)
        if xy.shape[0] == 0:
            return
        flat = xy[:, 0] * self.shape[1] + xy[:, 1]
        if np.unique(flat).size != flat.size:
            raise BeliefError("a cell may appear at most once per update")
        x, y = xy[:, 0], xy[:, 1]
        self._p[x, y] = bernoulli_update(self._p[x, y], det, self.p_detect, self.p_false_alarm)

    # -- queries ---------------------------------------------------------------------------

    def cell_entropy(self) -> FloatArray:
        """Per-cell binary entropy h(p[x, y]) in bits, shape (W, H)."""
        return binary_entropy(self._p)

    def entropy(self) -> float:
        """Spatial entropy H^sp = Σ_i h(p_i) in bits (§III-A)."""
        return float(self.cell_entropy().sum())

    def expected_entropy(self, counts: ArrayLike) -> float:
        """Exact E[H^sp] in bits after looking counts[x, y] times at each cell (eq. 13)."""
        c = np.asarray(counts)
        if c.shape != self.shape:
            raise BeliefError(f"counts must have shape {self.shape}, got {c.shape}")
        e = expected_entropy_after_looks(self._p, c, self.p_detect, self.p_false_alarm)
        return float(e.sum())

    def expected_entropy_table(self, k_max: int) -> FloatArray:
        """`expected_entropy_table` for this map: shape (k_max + 1, W, H), bits."""
        return expected_entropy_table(self._p, k_max, self.p_detect, self.p_false_alarm)

    def sample_maps(self, rng: np.random.Generator, k: int) -> NDArray[np.bool_]:
        """k occupancy maps M ~ p(M | Z), shape (k, W, H), drawn with `rng` (eq. 16 rollouts)."""
        if k < 0:
            raise BeliefError("number of sampled maps must be >= 0")
        return rng.random((int(k), *self.shape)) < self._p

    def __repr__(self) -> str:
        return (
            f"SpatialBelief(shape={self.shape}, n_candidates={self.n_candidates}, "
            f"p_detect={self.p_detect}, p_false_alarm={self.p_false_alarm}, "
            f"entropy={self.entropy():.3f} bits)"
        )
