"""Feasible H-step paths on the 8-connected grid (paper eq. 1–2) and their cached structure.

Every quantity a path's score depends on (cells it sees, how often, from which positions)
depends only on its *move sequence*, not on where it starts. So all 8^H move sequences are
enumerated once per horizon (cached), and a start cell only selects the feasible ones.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.world.actions import MOVES as WORLD_MOVES

__all__ = [
    "MAX_HORIZON",
    "MOVE_OFFSETS",
    "enumerate_paths",
    "feasible_moves",
    "feasible_sequences",
    "move_sequences",
]

IntArray = NDArray[np.int64]

#: The 8-connected motion primitives A_8 of eq. 2 — the world's `world.actions.MOVES`, their
#: one home — as an (8, 2) array in that fixed order (x-major, then y). Sequence indices are
#: base-8 numbers over this order with the *first* move most significant, so an argmax over
#: sequences breaks ties deterministically by first move.
MOVE_OFFSETS: NDArray[np.int64] = np.array(WORLD_MOVES, dtype=np.int64)
MOVE_OFFSETS.flags.writeable = False

#: Largest horizon enumerated: 8^7 ≈ 2.1 M sequences (29 MB of int8 offsets); 8^8 would
#: need 270 MB and is far beyond any per-step planning budget.
MAX_HORIZON = 7


def _check_horizon(horizon: int) -> int:
    h = int(horizon)
    if h != horizon or not 1 <= h <= MAX_HORIZON:
        raise ConfigError(f"path horizon must be an integer in [1, {MAX_HORIZON}], got {horizon!r}")
    return h


@lru_cache(maxsize=MAX_HORIZON)
def move_sequences(horizon: int) -> tuple[NDArray[np.int8], NDArray[np.int8]]:
    """All 8^H move sequences as (cumulative offsets (S, H, 2), bounding box (S, 4)), cached.

    `offsets[s, t]` is the position after t+1 moves relative to the start (start excluded);
    `bbox[s] = (min dx, min dy, max dx, max dy)` over the path, used to test feasibility.
    Both arrays are read-only int8.
    """
    h = _check_horizon(horizon)
    digits = np.indices((8,) * h).reshape(h, -1).T  # (S, H), first move most significant
    steps = MOVE_OFFSETS[digits]  # (S, H, 2)
    offsets = np.cumsum(steps, axis=1).astype(np.int8)
    bbox = np.concatenate([offsets.min(axis=1), offsets.max(axis=1)], axis=1).astype(np.int8)
    offsets.flags.writeable = False
    bbox.flags.writeable = False
    return offsets, bbox


def _check_grid(start: tuple[int, int], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    try:
        w, h = (int(s) for s in shape)
        x, y = (int(s) for s in start)
    except (TypeError, ValueError):
        raise ConfigError(f"need start (x, y) and shape (W, H), got {start!r}, {shape!r}") from None
    if w < 1 or h < 1:
        raise ConfigError(f"grid shape must be positive, got {(w, h)}")
    if not (0 <= x < w and 0 <= y < h):
        raise ConfigError(f"start {(x, y)} lies outside the {w}x{h} grid")
    return x, y, w, h


def feasible_sequences(
    start: tuple[int, int], horizon: int, shape: tuple[int, int]
) -> NDArray[np.bool_]:
    """(8^H,) mask of the move sequences that stay on a grid of `shape` = (W, H) from `start`."""
    x, y, w, hh = _check_grid(start, shape)
    _, bbox = move_sequences(horizon)
    b = bbox.astype(np.int64)
    return (x + b[:, 0] >= 0) & (y + b[:, 1] >= 0) & (x + b[:, 2] < w) & (y + b[:, 3] < hh)


def enumerate_paths(start: tuple[int, int], horizon: int, shape: tuple[int, int]) -> IntArray:
    """Every feasible 8-connected path of exactly `horizon` moves from `start` (eq. 1–2).

    Returns an int array (P, horizon, 2) of cells (x, y), start excluded, with 0 <= x < W
    and 0 <= y < H for `shape` = (W, H). Paths may revisit cells. P = 8^H from a cell at
    least H away from every border (32 768 at H = 5), fewer near borders, 0 on a 1×1 grid.
    Rows follow the base-8 order of `MOVE_OFFSETS` (first move most significant).
    """
    mask = feasible_sequences(start, horizon, shape)
    offsets, _ = move_sequences(horizon)
    return offsets[mask].astype(np.int64) + np.asarray(start, dtype=np.int64)


def feasible_moves(position: tuple[int, int], shape: tuple[int, int]) -> IntArray:
    """(n, 2) moves of `MOVE_OFFSETS` that keep the robot on the grid (eq. 2's restriction)."""
    x, y, w, h = _check_grid(position, shape)
    nxt = MOVE_OFFSETS + np.array([x, y])
    ok = (nxt[:, 0] >= 0) & (nxt[:, 0] < w) & (nxt[:, 1] >= 0) & (nxt[:, 1] < h)
    return MOVE_OFFSETS[ok].copy()
