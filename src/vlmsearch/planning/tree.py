"""The prefix tree of all 8^H move sequences, with everything a path score needs, cached.

A path's expected gain is a sum over its steps of *marginal* gains: the value of step t's
look at a cell depends only on how often (and from how many distinct positions) the same
path saw that cell before step t. Those counts depend only on the move prefix, relative to
the start, so they are computed once per (H, R, R_img, query policy) for the 1 + 8 + … + 8^H
prefixes and stored as flat indices into a per-plan gain table over a local window of
side L = 2(H + R) + 1 centred on the robot. Scoring all paths is then one gather and one
9-column sum per tree level, plus a broadcast add from parents to children — 8/7 · 8^H
(2R+1)^2 table reads in all, instead of 8^H · H · (2R+1)^2 for path-by-path counting.

Two sensor ranges (`config.SensorConfig`): looks (n_prev) count over the detection footprint
of radius R; query opportunities (m_prev and the new-opportunity flag) only where the cell is
within the camera's range R_img <= R of the position, as the episode images and queries.

By viewing distance (``by_distance``, for blur that grows with distance): query opportunities
are split into *near* ones (from the cell itself, d = 0) and *far* ones (1 <= d <= R_img),
counted separately before step t, and step t's opportunity says which kind it is — the
counts the distance-aware semantic gain tables (`planning.distance_blur`) are indexed by.

On a known map (issue 27) the codes depend on the walls: `window_feasible` masks the
prefixes the map's motion rule allows, and `sighted_codes` rewrites a window's codes with
line of sight — per plan, a gather of the hidden (pose, cell) pairs' decrements over the
prefixes that pass a hidden pose (a per-plan table over the hidden poses, or per-prefix
gathers in blocks when that table would be large), so the memory stays one copy of the
tree's codes. `planning.eig.map_window` caches both per window free mask.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.planning.paths import move_sequences
from vlmsearch.world.sensor import footprint_offsets

__all__ = ["PathLevel", "PathTree", "path_tree"]


@dataclass(frozen=True)
class PathLevel:
    """Depth-t prefixes (8^t of them, base-8 order; the parent of prefix i is i // 8).

    pos:    (8^t,) window index of the position reached at step t.
    new:    (8^t,) True when that position was not visited at an earlier step of the path
            (always True under a re-query-from-the-same-cell policy, where every visit queries).
    pos_new: (8^t,) `pos` where `new`, else L*L (a sentinel slot past the window).
    code:   (F, 8^t) flat index into a gain table of shape (H, H, 2, L*L):
            (n_prev, m_prev, opportunity, window cell) for each of the F = (2R+1)^2 cells in
            view at step t, where n_prev counts the earlier steps that saw the cell (radius
            R), m_prev the earlier *query opportunities* for it (distinct earlier positions
            within R_img of it, or all earlier steps within R_img under re-query), and
            opportunity says whether step t is one (`new` and the cell within R_img).
            By distance the table is (H, N_near, H, 3, L*L): (n_prev, near m_prev, far
            m_prev, opportunity 0 none / 1 near / 2 far, window cell), N_near = H under
            re-query, else 2 (a path's distinct positions include the cell at most once).
    """

    pos: NDArray[np.int32]
    new: NDArray[np.bool_]
    pos_new: NDArray[np.int32]
    code: NDArray[np.int32]


@dataclass(frozen=True)
class PathTree:
    """Cached prefix tree for horizon H, radii R and R_img (<= R) and a query policy."""

    horizon: int
    radius: int
    requery_same_cell: bool
    levels: tuple[PathLevel, ...]
    image_radius: int  # R_img <= R: the camera's range, over which opportunities count
    by_distance: bool = False  # opportunities split into near (d = 0) and far (d >= 1)

    @property
    def side(self) -> int:
        """Window side L = 2(H + R) + 1; the robot sits at window cell (H + R, H + R)."""
        return 2 * (self.horizon + self.radius) + 1

    @property
    def centre(self) -> int:
        return self.horizon + self.radius

    @property
    def near_slots(self) -> int:
        """Values the near m_prev takes by distance: 0..H−1 under re-query, else 0..1."""
        return _near_slots(self.horizon, self.requery_same_cell)

    @property
    def table_shape(self) -> tuple[int, ...]:
        """(n_prev, m_prev, opportunity, window cell) layout the `code` indices point into
        (by distance: (n_prev, near m_prev, far m_prev, opportunity kind, window cell))."""
        h, n = self.horizon, self.side * self.side
        return (h, self.near_slots, h, 3, n) if self.by_distance else (h, h, 2, n)


def _near_slots(h: int, requery_same_cell: bool) -> int:
    return h if requery_same_cell else min(h, 2)


def path_tree(
    horizon: int,
    radius: int,
    requery_same_cell: bool = False,
    image_radius: int | None = None,
    by_distance: bool = False,
) -> PathTree:
    """The (cached) prefix tree for horizon H, sensor radius R, the query policy and the
    imaging radius R_img (None: R; `SensorConfig.imaging_radius`); `by_distance` splits
    query opportunities into near (d = 0) and far (d >= 1) ones."""
    if radius < 0:
        raise ConfigError("sensor radius must be >= 0")
    ri = int(radius) if image_radius is None else int(image_radius)
    if not 0 <= ri <= radius:
        raise ConfigError(f"image radius must be in [0, {radius}], got {image_radius!r}")
    return _path_tree(int(horizon), int(radius), bool(requery_same_cell), ri, bool(by_distance))


@lru_cache(maxsize=16)
def _path_tree(h: int, radius: int, requery_same_cell: bool, ri: int, split: bool) -> PathTree:
    move_sequences(h)  # validates the horizon
    side = 2 * (h + radius) + 1
    c0 = h + radius
    fov = footprint_offsets(radius).astype(np.int16)  # (F, 2)
    imaged = np.abs(fov).max(axis=1) <= ri  # (F,) footprint cells the camera covers
    at_cell = np.abs(fov).max(axis=1) == 0  # (F,) the robot's own cell: a near look
    n_cells = side * side
    full = move_sequences(h)[0].astype(np.int16)  # (S, H, 2)
    key = (full[..., 0] + h) * (2 * h + 1) + (full[..., 1] + h)  # one int per position
    # first_visit[s, t]: step t reaches a cell not visited at an earlier step of the path
    first_visit = np.ones(key.shape, dtype=bool)
    for t in range(1, h):
        first_visit[:, t] = ~(key[:, :t] == key[:, t : t + 1]).any(axis=1)
    levels = []
    for t in range(1, h + 1):
        rows = np.arange(8**t) * 8 ** (h - t)  # one full sequence per depth-t prefix
        prefix = full[rows, :t]  # (P, t, 2)
        pos = prefix[:, -1]  # (P, 2)
        earlier = prefix[:, :-1]  # (P, t-1, 2)
        new = first_visit[rows, t - 1]
        cells = pos[:, None, :] + fov[None, :, :]  # (P, F, 2)
        dx = np.abs(earlier[:, :, None, 0] - cells[:, None, :, 0])
        dy = np.abs(earlier[:, :, None, 1] - cells[:, None, :, 1])
        sees = (dx <= radius) & (dy <= radius)  # (P, t-1, F)
        n_prev = sees.sum(axis=1)  # (P, F)
        images = sees if ri == radius else (dx <= ri) & (dy <= ri)  # earlier camera views
        if requery_same_cell:  # every step within R_img queries
            queries = images
            new_flag = np.ones(len(pos), dtype=bool)
        else:  # only first visits query
            queries = images & first_visit[rows, : t - 1, None]
            new_flag = new
        opportunity = new_flag[:, None] & imaged[None, :]  # (P, F)
        win = (cells[..., 0].astype(np.int64) + c0) * side + (cells[..., 1] + c0)
        if split:  # near (the cell itself) and far earlier opportunities, and this one's kind
            near = queries & (dx == 0) & (dy == 0)
            mn_prev = near.sum(axis=1).astype(np.int64)
            mf_prev = queries.sum(axis=1) - mn_prev
            kind = np.where(opportunity, np.where(at_cell[None, :], 1, 2), 0)
            nn = _near_slots(h, requery_same_cell)
            slot = ((n_prev.astype(np.int64) * nn + mn_prev) * h + mf_prev) * 3 + kind
        else:
            m_prev = queries.sum(axis=1)
            slot = (n_prev.astype(np.int64) * h + m_prev) * 2 + opportunity
        code = slot * n_cells + win
        pos_w = (pos[:, 0].astype(np.int64) + c0) * side + (pos[:, 1] + c0)
        pos_new = np.where(new_flag, pos_w, n_cells)
        arrays = [
            pos_w.astype(np.int32),
            new_flag,
            pos_new.astype(np.int32),
            np.ascontiguousarray(code.T.astype(np.int32)),
        ]
        for arr in arrays:
            arr.flags.writeable = False
        levels.append(PathLevel(*arrays))
    return PathTree(h, radius, requery_same_cell, tuple(levels), ri, split)


# -- a known map: feasible prefixes and line-of-sight codes (issue 27) ---------------------------


#: Entries per (prefix, footprint cell) block while line-of-sight codes are built.
_CHUNK = 1 << 22
#: Largest per-plan decrement table (2 × hidden poses × displacements × footprint cells).
_TABLE = 1 << 23


def window_feasible(tree: PathTree, moves: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], ...]:
    """Per level, the feasible depth-t prefixes on a map: (8^t,) masks, t = 1..H.

    `moves` (L*L, 8) is the map's `FloorPlan.move_table` over the planning window (False
    off the map): a prefix is feasible when its parent is and the parent's position allows
    its last move (the tree's children follow `world.actions.MOVES`, like the move table).
    """
    c = tree.centre * tree.side + tree.centre
    feas = moves[c].copy()
    out = [feas]
    for level in tree.levels[:-1]:
        feas = (feas[:, None] & moves[level.pos]).ravel()
        out.append(feas)
    return tuple(out)


@lru_cache(maxsize=16)
def _level_xy(
    h: int, radius: int, requery: bool, ri: int, split: bool
) -> tuple[tuple[NDArray[np.int64], ...], tuple[NDArray[np.int64], ...]]:
    """Per level, the window (x, y) of each prefix's position (int64), cached per tree."""
    tree = _path_tree(h, radius, requery, ri, split)
    xs = tuple(lv.pos.astype(np.int64) // tree.side for lv in tree.levels)
    ys = tuple(lv.pos.astype(np.int64) % tree.side for lv in tree.levels)
    for arr in (*xs, *ys):
        arr.flags.writeable = False
    return xs, ys


def _strides(tree: PathTree) -> tuple[int, int]:
    """Code strides of one more earlier look (n_prev) and one more far query (m_prev)."""
    h, n = tree.horizon, tree.side * tree.side
    if tree.by_distance:
        return tree.near_slots * h * 3 * n, 3 * n
    return 2 * h * n, 2 * n


def sighted_codes(
    tree: PathTree,
    view: NDArray[np.bool_],
    hidden: NDArray[np.bool_],
    feasible: tuple[NDArray[np.bool_], ...],
) -> tuple[NDArray[np.int32], ...]:
    """The tree's `code` arrays with line of sight: per level, (F, 8^t) int32.

    view (L*L, F): window pose × footprint offset in view (`world.visibility`); hidden
    (L*L, F): in the footprint, free, yet not in view (the pairs where the open-grid counts
    are wrong); feasible: `window_feasible`. A look at a cell the pose does not see points
    at the sentinel slot ``prod(table_shape)`` (a per-plan 0), and n_prev / m_prev count
    only the earlier looks (and query opportunities) that saw the cell: the open-grid code
    minus one n_prev stride per hidden earlier look and one m_prev stride per hidden earlier
    query (always far: a pose sees its own cell). Only feasible prefixes with a hidden pair
    on them are touched (others keep the open-grid code, exact there); infeasible ones are
    left as they are (their scores are masked).
    """
    h, n_cells = tree.horizon, tree.side * tree.side
    fov = footprint_offsets(tree.radius).astype(np.int64)
    n_fov, r = len(fov), tree.radius
    sentinel = int(np.prod(tree.table_shape))
    n_step, m_step = _strides(tree)
    # for a displacement d from an earlier pose a to the later pose and the later footprint
    # offset f: the cell's offset index from a (n_fov: outside a's footprint), and the code
    # decrement if a did not see it — one look, plus one query if a queried (q = 1) in R_img
    span = 2 * h - 1
    grid = np.arange(span) - (h - 1)
    disp = np.stack(np.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 1, 2)
    rel = disp + fov[None]  # (D, F, 2)
    cheb = np.abs(rel).max(axis=2)
    o_idx = np.where(cheb <= r, (rel[..., 0] + r) * (2 * r + 1) + (rel[..., 1] + r), n_fov)
    step = np.stack([np.full(cheb.shape, n_step), n_step + m_step * (cheb <= tree.image_radius)])
    step = step.astype(np.int32)  # (2, D, F)
    hidden_pose: NDArray[np.bool_] = np.asarray(hidden.any(axis=1))
    hp = [hidden_pose[lv.pos] & f for lv, f in zip(tree.levels, feasible, strict=True)]
    # the earlier poses (steps 1..H-1) of feasible prefixes that have a hidden pair
    earlier = [lv.pos[m] for lv, m in zip(tree.levels[:-1], hp[:-1], strict=True)]
    poses = np.unique(np.concatenate([np.zeros(0, dtype=np.int32), *earlier]))
    n_disp = span * span
    ar = np.arange(n_fov)
    n_k = len(poses) + 1
    table = 2 * n_k * n_disp * n_fov <= _TABLE
    if table:  # dec[q, k, d, f], hidden pose k (0: none): one gather per step and prefix
        kmap = np.zeros(n_cells, dtype=np.int64)
        kmap[poses] = np.arange(1, n_k)
        hid = np.zeros((n_k, n_disp, n_fov), dtype=bool)
        hid[1:] = np.concatenate([hidden[poses], np.zeros((n_k - 1, 1), bool)], axis=1)[:, o_idx]
        dec_flat = (hid[None] * step[:, None]).astype(np.int32).ravel()
    else:  # too large a table (long horizon, wide footprint): gather per prefix instead
        hidden_ext = np.zeros((n_cells, n_fov + 1), dtype=bool)
        hidden_ext[:, :n_fov] = hidden
    xs, ys = _level_xy(
        tree.horizon, tree.radius, tree.requery_same_cell, tree.image_radius, tree.by_distance
    )
    chunk = max(1, _CHUNK // n_fov)
    out = []
    for t, level in enumerate(tree.levels, start=1):
        code = level.code
        acc: NDArray[np.int32] | None = None  # (8^t, F) decrements of the earlier looks
        for s in range(1, t):
            if not hp[s - 1].any():
                continue
            rep = 8 ** (t - s)
            rows_all = np.nonzero(np.repeat(hp[s - 1], rep) & feasible[t - 1])[0]
            if rows_all.size and acc is None:
                acc = np.zeros((code.shape[1], n_fov), dtype=np.int32)
            dense = 2 * rows_all.size > code.shape[1] and code.size <= _CHUNK
            if table and dense and acc is not None:
                # most prefixes touched: every one at once (pose 0 of the table adds 0)
                a = np.repeat(tree.levels[s - 1].pos, rep)
                q = np.repeat(tree.levels[s - 1].new, rep).astype(np.int64)
                dc = (xs[t - 1] - np.repeat(xs[s - 1], rep) + h - 1) * span + (
                    ys[t - 1] - np.repeat(ys[s - 1], rep) + h - 1
                )
                base = ((q * n_k + kmap[a]) * n_disp + dc) * n_fov
                acc += dec_flat.take(base[:, None] + ar)
                continue
            for b in range(0, rows_all.size, chunk):
                rows = rows_all[b : b + chunk]
                anc = rows // rep
                a = tree.levels[s - 1].pos[anc]
                q = tree.levels[s - 1].new[anc].astype(np.int64)  # a query step (first visit)
                dc = (xs[t - 1][rows] - xs[s - 1][anc] + h - 1) * span + (
                    ys[t - 1][rows] - ys[s - 1][anc] + h - 1
                )
                if table:
                    base = ((q * n_k + kmap[a]) * n_disp + dc) * n_fov
                    vals = dec_flat.take(base[:, None] + ar)
                else:
                    vals = hidden_ext[a[:, None], o_idx[dc]] * step[q, dc]
                assert acc is not None
                acc[rows] += vals
        touched = acc is not None
        if acc is not None:
            code = code - acc.T
        rows = np.nonzero(hp[t - 1])[0]
        if rows.size:
            if not touched:
                code, touched = code.copy(), True
            seen = view[level.pos[rows]].T  # (F, n)
            code[:, rows] = np.where(seen, code[:, rows], sentinel)
        if touched:
            code = np.ascontiguousarray(code, dtype=np.int32)
            code.flags.writeable = False
        out.append(code)
    return tuple(out)
