"""Distance blur as the planner models it: a look's viewing distance shifts its quality quantile.

The camera blurs a view taken from Chebyshev distance d at min(1, b + s·d), b ~ U[low, high]
the view's own draw (`config.BlurConfig`, s = ``distance_slope``). Image quality falls
monotonically with blur, so a look whose quality quantile at distance 0 is u (u → 1 the
sharpest; b(u) = low + (1 − u)(high − low)) has the quality of blur min(1, b(u) + s·d), i.e.
the quantile

    u'(u, d) = clip(1 − (min(1, b(u) + s·d) − low) / (high − low), 0, 1)
             = max(0, u − s·d / (high − low))          (U[0, 1]: max(0, u − s·d))

and, for high = low, u' = 0 for every s·d > 0 (blurrier than any base view: the lowest
quantile). The semantic gain tables (`planning.semantic_gain`) then count a candidate's looks
in two classes, *near* (d = 0: from the candidate's own cell) and *far* (1 <= d <= R_img),
and value a far look at d = R_img: exact for an imaging radius R_img <= 1, the worst case of
the ring (pessimistic for looks at 1 <= d < R_img) beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlmsearch.config import BlurConfig
from vlmsearch.errors import ConfigError

__all__ = ["DistanceBlur", "look_pairs", "pair_grid", "pair_sums"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DistanceBlur:
    """The planner's distance-blur model: slope s, base range [low, high], far distance."""

    slope: float
    low: float
    high: float
    #: The distance far looks (1 <= d <= R_img) are valued at: R_img, their worst case.
    far: int

    def __post_init__(self) -> None:
        if not (self.slope > 0.0 and 0.0 <= self.low <= self.high <= 1.0 and self.far >= 1):
            raise ConfigError("distance blur needs slope > 0, 0 <= low <= high <= 1, far >= 1")

    @classmethod
    def from_config(cls, blur: BlurConfig, image_radius: int) -> DistanceBlur | None:
        """The model for `blur` and the camera's range, or None where no look is blurred by
        distance (slope 0, or an imaging radius of 0: every look is from the object's cell)."""
        if blur.distance_slope <= 0.0 or image_radius < 1:
            return None
        return cls(float(blur.distance_slope), float(blur.low), float(blur.high), int(image_radius))

    @property
    def key(self) -> tuple[float, float, float, int]:
        return (self.slope, self.low, self.high, self.far)

    def quantile(self, u: ArrayLike, distance: int) -> FloatArray:
        """u'(u, d): the quality quantile of a look at `distance` whose base quantile is `u`."""
        q = np.asarray(u, dtype=np.float64)
        added = self.slope * int(distance)
        if added <= 0.0:
            return q
        if self.high <= self.low:
            return np.zeros_like(q)
        return np.maximum(q - added / (self.high - self.low), 0.0)


def look_pairs(k_max: int, near_max: int) -> NDArray[np.int64]:
    """(P, 2) look counts (k_near, k_far) with 1 <= k_near + k_far <= k_max, k_near <= near_max.

    Without re-query from a cell a path gives a candidate at most one near look (its own
    cell, visited once as a new position), so ``near_max = 1`` there.
    """
    pairs = [
        (kn, kf)
        for kn in range(min(near_max, k_max) + 1)
        for kf in range(k_max - kn + 1)
        if kn + kf >= 1
    ]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def pair_grid(k_max: int, near_max: int) -> NDArray[np.int64]:
    """(k_max + 1, k_max + 1) column of each (k_near, k_far) in `look_pairs` order, 0 for (0, 0).

    Impossible counts (k_near > near_max or k_near + k_far > k_max) point at the clipped
    pair; a path never reaches them.
    """
    pairs = look_pairs(k_max, near_max)
    column = {(int(a), int(b)): i + 1 for i, (a, b) in enumerate(pairs)}
    column[(0, 0)] = 0
    grid = np.zeros((k_max + 1, k_max + 1), dtype=np.int64)
    for kn in range(k_max + 1):
        for kf in range(k_max + 1):
            n = min(kn, near_max, k_max)
            grid[kn, kf] = column[(n, min(kf, k_max - n))]
    return grid


def pair_sums(near: FloatArray, far: FloatArray, pairs: NDArray[np.int64]) -> FloatArray:
    """Summed increments per look-count pair: near, far (S, K, ...) → (S, P, ...).

    Pair (k_near, k_far) takes common-random-number looks 0..k_near − 1 as near looks and
    the next k_far as far ones: near[:, :k_near].sum + far[:, k_near : k_near + k_far].sum.
    """
    s = near.shape[0]
    zero = np.zeros((s, 1, *near.shape[2:]))
    c_near = np.concatenate([zero, np.cumsum(near, axis=1)], axis=1)  # (S, K + 1, ...)
    out = np.empty((s, len(pairs), *near.shape[2:]))
    for kn in np.unique(pairs[:, 0]):
        rows = np.nonzero(pairs[:, 0] == kn)[0]
        run = np.concatenate([zero, np.cumsum(far[:, kn:], axis=1)], axis=1)  # (S, K−kn+1, ...)
        out[:, rows] = c_near[:, kn, None] + run[:, pairs[rows, 1]]
    return out
