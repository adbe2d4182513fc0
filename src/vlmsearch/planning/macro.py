"""Macro-actions past the horizon: goals on the free-cell graph and the EIG of the paths there.

The pure functions behind ``eig-global`` (`planning.eig_global`, DESIGN §9 "Long horizons").
A macro-action is a shortest path on the known map's motion graph (`planning.navigation`'s
`ShortestPathTree`, scipy ``csgraph``) from the robot to one *goal* cell; it is valued by the
same two terms as the local H-step paths, over the whole path:

* spatial EIG, exact (eq. 13): Σ_c h(p_c) − E_{k_c}(p_c), k_c the number of path cells that
  see c in line of sight (THE visibility table, `world.visibility`) — as
  `spatial_eig.spatial_eig_exact` counts it;
* semantic EIG, the per-candidate decomposition of `planning.semantic_gain` (eq. 17): every
  known candidate j gets G_j(m_j) for its query opportunities m_j along the path (the
  distinct path cells that image it, in line of sight, within R_img, not already used) —
  by distance (near: its own cell; far: 1 <= d <= R_img) under distance blur — and every
  other free cell c the path images adds p_c · G_new(m_c), the discovery value, as
  `semantic_eig.semantic_eig_path` sums it. Counts past the tables' k_max = H are clipped
  there (the gains have saturated by then; a lower bound otherwise).

Goals (`candidate_goals`, `cluster_goals`): a known candidate's own cell where its sharp
look (d = 0, no distance blur on it) is still to be had — else its nearest unused viewpoint
— valued by that one look; and, for each 8-connected cluster of *uncertain* free cells (a
cell's one-look value α·Δ_sp + β·p·G_new at least the mean over the open free cells:
`look_value_map`), its entry (the cluster cell fewest moves away: the frontier) and its
centre (the cluster cell nearest its value-weighted centroid: the region). The proxies
(one-look or cluster value per move) only pick the few goals valued exactly (`pick_goals`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from vlmsearch.belief.count import grid_weights
from vlmsearch.belief.spatial import binary_entropy, expected_entropy_after_looks
from vlmsearch.numerics import fdot, quantize
from vlmsearch.planning.navigation import ShortestPathTree
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility

__all__ = [
    "GOAL_KINDS",
    "MacroGoal",
    "StackedViews",
    "candidate_goals",
    "cluster_goals",
    "look_value_map",
    "path_gains",
    "pick_goals",
    "stack_views",
    "viewpoints",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: 8-connectivity of `cluster_goals`' clusters.
_EIGHT = np.ones((3, 3), dtype=bool)

#: Goal kinds, in tie-break order.
GOAL_KINDS = ("candidate", "frontier", "region")


@dataclass(frozen=True)
class MacroGoal:
    """A goal cell of a macro-action, its kind (`GOAL_KINDS`) and its ranking proxy."""

    cell: Cell
    kind: str
    proxy: float  # value of the look (candidate) or of the cluster, bits, before / moves


def _offset_index(dx: IntArray, dy: IntArray, radius: int) -> IntArray:
    """Index of offset (dx, dy) in `world.sensor.footprint_offsets(radius)` (x-major)."""
    return (dx + radius) * (2 * radius + 1) + (dy + radius)


def viewpoints(
    vis: Visibility, cell: Cell, image_radius: int, used: frozenset[Cell]
) -> tuple[IntArray, NDArray[np.bool_]]:
    """(n, 2) free cells from which the camera images `cell` (in view, within R_img), not
    in `used`, x-major; and whether each is the cell itself (a near, sharp look)."""
    r = vis.radius
    w, h = vis.plan.shape
    span = np.arange(-image_radius, image_radius + 1)
    dx, dy = (a.ravel() for a in np.meshgrid(span, span, indexing="ij"))
    vx, vy = int(cell[0]) - dx, int(cell[1]) - dy  # the viewpoint sees offset (dx, dy)
    on = (vx >= 0) & (vx < w) & (vy >= 0) & (vy < h)
    vx, vy, dx, dy = vx[on], vy[on], dx[on], dy[on]
    ok = vis.mask[vx, vy, _offset_index(dx, dy, r)]
    if used:
        ok &= np.array([(int(a), int(b)) not in used for a, b in zip(vx, vy, strict=True)])
    cells = np.stack([vx[ok], vy[ok]], axis=1).astype(np.int64)
    return cells, (dx[ok] == 0) & (dy[ok] == 0)


@dataclass(frozen=True, eq=False)
class StackedViews:
    """The known candidates' unused viewpoints (`viewpoints`, one pair per candidate) in one
    set of arrays, built once while they do not change (most steps ask nothing).

    owners: the candidates (indices into the known list) with at least one viewpoint;
    vps (V, 2), near (V,): their viewpoints, owner after owner; own (V,): each viewpoint's
    position in `owners`; starts: where each owner's run begins (`np.add.reduceat`).
    """

    n_known: int
    owners: IntArray
    vps: IntArray
    near: NDArray[np.bool_]
    own: IntArray
    starts: IntArray


def stack_views(views: Sequence[tuple[IntArray, NDArray[np.bool_]]]) -> StackedViews:
    """`StackedViews` of per-candidate `viewpoints` pairs (read-only arrays)."""
    owners = [j for j in range(len(views)) if len(views[j][0])]
    sizes = np.array([len(views[j][0]) for j in owners], dtype=np.int64)
    if owners:
        vps = np.concatenate([views[j][0] for j in owners]).astype(np.int64)
        near = np.concatenate([views[j][1] for j in owners])
    else:
        vps, near = np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=bool)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    out = StackedViews(
        len(views),
        np.asarray(owners, dtype=np.int64),
        vps,
        near,
        np.repeat(np.arange(len(owners), dtype=np.int64), sizes),
        starts,
    )
    for a in (out.owners, out.vps, out.near, out.own, out.starts):
        a.flags.writeable = False
    return out


def _stacked(views: Sequence[tuple[IntArray, NDArray[np.bool_]]] | StackedViews) -> StackedViews:
    return views if isinstance(views, StackedViews) else stack_views(views)


def look_value_map(
    d_sp: FloatArray | None,
    p: FloatArray,
    g_new_first: float,
    alpha: float,
    beta: float,
    open_cells: NDArray[np.bool_],
) -> FloatArray:
    """(W, H) value of one more look at each open cell: α·Δ_sp (the exact gain of a first
    look, `spatial_eig.spatial_marginal_table` row 0) + β·p·G_new(one look); 0 elsewhere."""
    v = beta * g_new_first * p
    if d_sp is not None and alpha > 0:
        v = v + alpha * d_sp
    return np.where(open_cells, v, 0.0)


def uncertain_cells(value: FloatArray, open_cells: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Open cells whose one-look value is at least the mean over the open cells (quantized
    comparison: at the start every cell ties and all are uncertain)."""
    n = int(open_cells.sum())
    if n == 0:
        return np.zeros_like(open_cells)
    mean = float(value[open_cells].sum()) / n
    return open_cells & (quantize(value) >= quantize(mean)) & (value > 0)


def candidate_goals(
    cells: Sequence[Cell],
    views: Sequence[tuple[IntArray, NDArray[np.bool_]]] | StackedViews,
    look_gain: FloatArray,
    tree: ShortestPathTree,
) -> list[MacroGoal]:
    """One goal per known candidate with a look to be had: its own cell when unused (the
    sharp look), else its nearest unused viewpoint (first in BFS order). `views[j]` are
    candidate j's unused viewpoints (`viewpoints`, or all of them stacked: `stack_views`);
    `look_gain[j]` = (value of a near look, of a far look), already weighted."""
    sv = _stacked(views)
    owners = sv.owners
    if not len(owners):
        return []
    h = tree.hops.shape[1]
    big = np.iinfo(np.int64).max
    own, vps = sv.own, sv.vps
    nodes = vps[:, 0] * h + vps[:, 1]
    first = np.full(len(owners), big, dtype=np.int64)  # nearest viewpoint, first in BFS order
    np.minimum.at(first, own, tree.rank[nodes])
    has_near = np.zeros(len(owners), dtype=bool)
    np.logical_or.at(has_near, own, sv.near)
    own_cell = np.array([int(cells[j][0]) * h + int(cells[j][1]) for j in owners.tolist()])
    far_node = tree.order[np.where(first < big, first, 0)].astype(np.int64)
    goal = np.where(has_near, own_cell, far_node)
    gains = np.asarray(look_gain, dtype=np.float64)[owners]
    value = np.where(has_near, gains[:, 0], gains[:, 1])
    ok = (has_near | (first < big)) & np.isfinite(tree.hops.ravel()[goal]) & (quantize(value) > 0)
    return [
        MacroGoal((int(goal[i]) // h, int(goal[i]) % h), "candidate", float(value[i]))
        for i in np.flatnonzero(ok)
    ]


@lru_cache(maxsize=8)
def _coordinates(w: int, h: int) -> tuple[FloatArray, FloatArray]:
    """(x, y) of every cell of a (w, h) map, flattened x-major, as floats (read-only)."""
    xs = np.repeat(np.arange(w, dtype=np.float64), h)
    ys = np.tile(np.arange(h, dtype=np.float64), w)
    for a in (xs, ys):
        a.flags.writeable = False
    return xs, ys


def cluster_goals(
    value: FloatArray,
    uncertain: NDArray[np.bool_],
    tree: ShortestPathTree,
    limit: tuple[int, int, Cell | None] | None = None,
) -> list[MacroGoal]:
    """Entry and centre of every 8-connected cluster of uncertain cells (module docstring).

    Entry: the cluster's reachable cell first in BFS order (fewest moves); centre: its
    reachable cell nearest the value-weighted centroid (Euclidean; ties x-major). Both
    carry the cluster's value mass Σ value as their proxy; a centre equal to the entry is
    listed once (as the entry). `limit` = (k, min_moves, keep) lists only what `pick_goals`
    can choose from them with those arguments: the k best past `min_moves` by its ranking,
    and the goal at `keep` (at least one move away) — the same goals, without building
    hundreds of them on a large map.
    """
    reach = uncertain & np.isfinite(tree.hops)
    labels = np.zeros(reach.shape, dtype=np.intp)
    n = ndimage.label(reach, structure=_EIGHT, output=labels)
    if n == 0:
        return []
    w, h = reach.shape
    cell = np.flatnonzero(reach.ravel())  # the clusters' cells (node = flat index), x-major
    lab = labels.ravel()[cell]  # per-label sums below add the same values in the same order
    val = value.ravel()[cell]  # as over the whole map: bincount accumulates in input order
    xs, ys = (a[cell] for a in _coordinates(w, h))
    mass = np.bincount(lab, weights=val, minlength=n + 1)
    cx = np.bincount(lab, weights=val * xs, minlength=n + 1) / np.where(mass > 0, mass, 1.0)
    cy = np.bincount(lab, weights=val * ys, minlength=n + 1) / np.where(mass > 0, mass, 1.0)
    d2 = (xs - cx[lab]) ** 2 + (ys - cy[lab]) ** 2
    # per label, without a sort (ufunc.at is O(n)): the cells nearest the centroid, then the
    # first of them in x-major order; and the cell first in BFS order (fewest moves)
    big = np.iinfo(np.int64).max
    near = np.full(n + 1, np.inf)
    np.minimum.at(near, lab, d2)
    tie = np.flatnonzero(d2 == near[lab])
    centre = np.full(n + 1, big, dtype=np.int64)
    np.minimum.at(centre, lab[tie], cell[tie])
    first = np.full(n + 1, big, dtype=np.int64)
    np.minimum.at(first, lab, tree.rank[cell])
    entry = tree.order[first[1:]].astype(np.int64)
    centre_node = centre[1:]  # flat index = node (x-major)
    flat = np.stack([entry, centre_node], axis=1).ravel()  # per cluster: entry, then centre
    kind = np.tile(np.array([1, 2]), n)
    proxy = np.repeat(mass[1:], 2)
    listed = np.ones(2 * n, dtype=bool)
    listed[1::2] = centre_node != entry  # a centre equal to the entry is listed once
    idx = np.flatnonzero(listed)
    if limit is not None:
        k, min_moves, keep = limit
        hops = tree.hops.ravel()[flat]  # moves to each listed goal
        past = idx[hops[idx] > min_moves]
        rate = quantize(proxy[past] / hops[past])
        gx, gy = flat[past] // h, flat[past] % h
        top = past[np.lexsort((gy, gx, kind[past], -rate))[:k]]  # `pick_goals`' ranking
        chosen = set(top.tolist())
        if keep is not None:
            at = idx[flat[idx] == int(keep[0]) * h + int(keep[1])]
            chosen.update(int(i) for i in at if hops[i] >= 1)
        idx = np.array(sorted(chosen), dtype=np.int64)
    return [
        MacroGoal((int(flat[i]) // h, int(flat[i]) % h), GOAL_KINDS[int(kind[i])], float(proxy[i]))
        for i in idx
    ]


def pick_goals(
    candidates: list[MacroGoal],
    clusters: list[MacroGoal],
    tree: ShortestPathTree,
    k: int,
    min_moves: int,
    keep: Cell | None = None,
) -> list[MacroGoal]:
    """The `k` goals valued exactly: reachable, more than `min_moves` moves away (past the
    horizon), ranked by proxy per move (quantized; ties by kind, then cell). Candidates get
    up to max(1, k // 2) slots, clusters the rest; a kind that has fewer passes its slots on.
    The goal at `keep` (the one being followed), while still in the pool and at least one
    move away, is listed first whatever its distance, and takes one of the `k` slots.
    """
    kept = [g for g in (*candidates, *clusters) if g.cell == keep and tree.hops[g.cell] >= 1]
    if kept:
        k -= 1
        candidates = [g for g in candidates if g.cell != keep]
        clusters = [g for g in clusters if g.cell != keep]
        if k == 0:  # goals = 1: the kept goal is the budget
            return kept[:1]

    def ranked(goals: list[MacroGoal]) -> list[MacroGoal]:
        keep = [g for g in goals if tree.hops[g.cell] > min_moves]
        uniq: dict[Cell, MacroGoal] = {}
        for g in keep:
            uniq.setdefault(g.cell, g)
        keep = list(uniq.values())
        if not keep:
            return []
        rate = quantize(np.array([g.proxy / float(tree.hops[g.cell]) for g in keep]))
        kind = np.array([GOAL_KINDS.index(g.kind) for g in keep])
        gx = np.array([g.cell[0] for g in keep])
        gy = np.array([g.cell[1] for g in keep])
        order = np.lexsort((gy, gx, kind, -rate))
        return [keep[i] for i in order]

    a, b = ranked(candidates), ranked(clusters)
    n_a = min(len(a), max(1, k // 2) if b else k)
    n_b = min(len(b), k - n_a)
    n_a = min(len(a), k - n_b)
    chosen = a[:n_a] + [g for g in b[:n_b] if g.cell not in {c.cell for c in a[:n_a]}]
    return kept[:1] + chosen


def _look_gains(p: FloatArray, k: IntArray, p_d: float, p_fa: float) -> FloatArray:
    """h(p) − E[h(p') | k looks] (eq. 13) per entry, computed once per distinct (p, k): most
    cells of a path's view share the prior's p."""
    up, inv = np.unique(p, return_inverse=True)
    span = int(k.max()) + 1
    uc, cinv = np.unique(inv * span + k, return_inverse=True)
    pk, kk = up[uc // span], uc % span
    gain = binary_entropy(pk) - expected_entropy_after_looks(pk, kk, p_d, p_fa)
    return gain[cinv]


def path_gains(
    paths: Sequence[IntArray],
    p: FloatArray,
    vis: Visibility,
    image_radius: int,
    p_detect: float,
    p_false_alarm: float,
    known: Sequence[Cell],
    known_views: Sequence[tuple[IntArray, NDArray[np.bool_]]] | StackedViews,
    g_known: FloatArray,
    g_new: FloatArray,
    near_max: int,
    new_rows: tuple[FloatArray, tuple[float, ...]] | None = None,
    spatial: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """(I_sp, I_sem) of each path ((L_i, 2) cells, start excluded), bits (module docstring).

    `known_views[j]` = candidate j's unused viewpoints and near flags (`viewpoints`; or all
    of them stacked, `stack_views`);
    `g_known` (N_t, k+1[, k+1]) and `g_new` (k+1[, k+1]) the thinned per-opportunity
    tables (`SemanticGainModel.tables`), 2-D (near, far) under distance blur; `new_rows` =
    (thinned G_new rows per grid occupancy, the grid) under an uncertain count. Sums run in
    a fixed order (``np.bincount``, `numerics.fdot`): no BLAS.
    """
    n_paths = len(paths)
    w, h = p.shape
    n_cells = w * h
    i_sp = np.zeros(n_paths)
    i_sem = np.zeros(n_paths)
    if n_paths == 0:
        return i_sp, i_sem
    lens = np.array([len(q) for q in paths], dtype=np.int64)
    if lens.sum() == 0:
        return i_sp, i_sem
    pos = np.concatenate([np.asarray(q, dtype=np.int64).reshape(-1, 2) for q in paths])
    pid = np.repeat(np.arange(n_paths), lens)
    offsets = vis.offsets
    rows = vis.mask[pos[:, 0], pos[:, 1]]  # (M, F) in view, line of sight
    cells = pos[:, None, :] + offsets[None]
    flat = cells[..., 0] * h + cells[..., 1]
    key = pid[:, None] * n_cells + flat  # (path, cell) pairs; np.unique sorts them, so the
    pf = p.ravel()  # sums below run in (path, cell) order whatever the paths' overlaps
    cam = np.abs(offsets).max(axis=1) <= image_radius
    seen: tuple[IntArray, IntArray] | None = None  # (path, cell) pairs in view, and looks
    if spatial:
        nz, counts = seen = np.unique(key[rows], return_counts=True)
        i_sp = np.bincount(
            nz // n_cells,
            weights=_look_gains(pf[nz % n_cells], counts, p_detect, p_false_alarm),
            minlength=n_paths,
        ).astype(np.float64)
    split = g_new.ndim == 2
    k_max = g_new.shape[0] - 1
    # semantic, known candidates: opportunities at their unused viewpoints along each path
    pos_key = pid * n_cells + pos[:, 0] * h + pos[:, 1]
    on_path = np.zeros(n_paths * n_cells, dtype=bool)
    on_path[pos_key] = True
    sv = _stacked(known_views)
    if len(sv.owners):
        vps, nears, starts = sv.vps, sv.near, sv.starts
        hit = on_path.reshape(n_paths, n_cells)[:, vps[:, 0] * h + vps[:, 1]]  # (P, V)
        n_near = np.add.reduceat((hit & nears[None]).astype(np.int64), starts, axis=1)
        n_far = np.add.reduceat((hit & ~nears[None]).astype(np.int64), starts, axis=1)
        jj = sv.owners[None, :]
        if split:
            nn = np.minimum(n_near, near_max)
            gk = g_known[jj, nn, np.minimum(n_far, k_max - nn)]  # (P, J)
        else:
            gk = g_known[jj, np.minimum(n_near + n_far, k_max)]
        i_sem += np.cumsum(gk, axis=1)[:, -1]  # sequential, candidate order: no BLAS
    # semantic, discoveries: every other free cell the camera images along the path
    if seen is not None and cam.all():  # the camera images the whole view: same pairs
        nz, looks = seen
    else:
        nz, looks = np.unique(key[:, cam][rows[:, cam]], return_counts=True)
    if known:
        is_known = np.zeros(n_cells, dtype=bool)
        is_known[[int(c[0]) * h + int(c[1]) for c in known]] = True
        keep = ~is_known[nz % n_cells]  # a known candidate is not a discovery
        nz, looks = nz[keep], looks[keep]
    if nz.size:
        c = nz % n_cells
        n_near = on_path[nz].astype(np.int64)  # the path passes the cell itself (once)
        n_far = looks - n_near
        if split:
            nn = np.minimum(n_near, near_max)
            idx: tuple[IntArray, ...] = (nn, np.minimum(n_far, k_max - nn))
        else:
            idx = (np.minimum(n_near + n_far, k_max),)
        if new_rows is None:
            g = g_new[idx]
        else:
            table, grid = new_rows
            wts = grid_weights(pf[c], grid)  # (n, G)
            g = fdot(wts, np.moveaxis(table, 0, -1)[idx], -1)
        i_sem += np.bincount(nz // n_cells, weights=pf[c] * g, minlength=n_paths)
    return i_sp, i_sem
