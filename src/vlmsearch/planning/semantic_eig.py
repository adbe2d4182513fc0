"""Semantic expected information gain of a path (paper eq. 14 and 17), in bits.

I_sem(τ) = H^sem_t − E[H^sem_{t+H} | τ] with H^sem the eq. 12 identity entropy, marginalized
over the VLM outcomes a path would produce under the semantic observation model. The
approximation the planner uses — a per-candidate decomposition into gain tables G_j(m) and
G_new(m) over query opportunities, with the query policy it assumes — is documented and
built in `planning.semantic_gain` (re-exported here); the identity maths in odds space is
`belief.identity`. This module evaluates the approximation on one path
(`semantic_eig_path`) and checks it against a brute-force joint Monte Carlo
(`semantic_eig_reference`).

`semantic_eig_reference` is a brute-force joint Monte Carlo over all outcomes of one path
(real per-step policy, joint discoveries, revisits). On small dense cases (6×6 grid, N =
3..7, 0..2 known candidates, H = 4; `tests/planning/test_semantic_eig.py`) the
approximation is within 6.5 % of it on average (max 15 %, correlation 0.98 across paths);
with a single candidate or possible discovery on the path it agrees within sampling noise.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from vlmsearch.belief.count import (
    CountPrior,
    grid_weights,
    poisson_binomial,
    undiscovered_mass_batch,
)
from vlmsearch.belief.identity import (
    entropy_from_odds,
    log_fused_distribution,
    odds_from_log_evidence,
    odds_sums,
    odds_sums_batch,
)
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.belief.semantic import EPS_Q
from vlmsearch.numerics import fdot
from vlmsearch.planning.semantic_gain import (
    SemanticGainModel,
    target_weights,
)
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_offsets
from vlmsearch.world.visibility import Visibility

__all__: list[str] = []


# ---------------------------------------------------------------------------------------------
# per-path evaluation and the brute-force reference


def _imaged(vis: Visibility | None, pos: Cell, cells: np.ndarray, radius: int) -> np.ndarray:
    """(n,) whether the camera at `pos` images each of `cells` (n, 2): within Chebyshev
    `radius` and, on a known map (`vis`), in line of sight (`Visibility.images`)."""
    d = cells - np.asarray(pos, dtype=np.int64)
    ok = np.abs(d).max(axis=1) <= radius if len(cells) else np.zeros(0, dtype=bool)
    if vis is not None and ok.any():
        r = vis.radius
        f = np.where(ok, (d[:, 0] + r) * (2 * r + 1) + (d[:, 1] + r), 0)
        ok &= vis.mask[pos[0], pos[1], f]
    return ok


def _opportunities(
    path: np.ndarray,
    target: Cell,
    radius: int,
    excluded: frozenset[Cell],
    requery: bool,
    vis: Visibility | None = None,
) -> int:
    m = 0
    seen: set[Cell] = set()
    cell = np.array([target], dtype=np.int64)
    for x, y in path:
        pos = (int(x), int(y))
        if not _imaged(vis, pos, cell, radius)[0]:
            continue
        if not requery and (pos in seen or pos in excluded):
            continue
        seen.add(pos)
        m += 1
    return m


def _seen_cells(
    pts: np.ndarray, shape: tuple[int, ...], radius: int, vis: Visibility | None
) -> set[Cell]:
    """Grid cells some position of the path images (within `radius`, in line of sight)."""
    out: set[Cell] = set()
    offsets = footprint_offsets(radius)
    for x, y in pts:
        pos = (int(x), int(y))
        cells = offsets + np.asarray(pos, dtype=np.int64)
        on = (cells[:, 0] >= 0) & (cells[:, 0] < shape[0])
        on &= (cells[:, 1] >= 0) & (cells[:, 1] < shape[1])
        cells = cells[on]
        cells = cells[_imaged(vis, pos, cells, radius)]
        out.update((int(cx), int(cy)) for cx, cy in cells)
    return out


def semantic_eig_path(
    gain: SemanticGainModel,
    state: SemanticState,
    occupancy: ArrayLike,
    path: ArrayLike,
    radius: int,
    p_detect: float,
    requery_same_cell: bool = False,
    visibility: Visibility | None = None,
) -> float:
    """The approximate I_sem of one path (the decomposition of `planning.semantic_gain`), bits.

    The planner evaluates the same quantity for all paths at once through the path tree;
    this per-path form is its reference and what tests compare to `semantic_eig_reference`.
    `radius` is the camera's range; with `visibility` (a known map's table, sensor radius
    >= `radius`) a query opportunity needs line of sight to the candidate.
    """
    p = np.asarray(occupancy, dtype=np.float64)
    pts = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    g_known, g_new = gain.tables(state, p_detect)
    total = 0.0
    for j, cell in enumerate(state.cells):
        m = _opportunities(pts, cell, radius, state.queried_from[j], requery_same_cell, visibility)
        total += float(g_known[j, min(m, gain.k_max)])
    known = set(state.cells)
    cand = _seen_cells(pts, p.shape, radius, visibility) - known
    rows = gain.new_gains_by_cell_p(state)  # an uncertain count: G_new by cell occupancy
    block = state.undiscovered
    if rows is not None and block is not None:
        g_rows = gain.thin(rows[:0], rows, p_detect)[1]
    for cell in cand:
        m = _opportunities(pts, cell, radius, frozenset(), requery_same_cell, visibility)
        g_cell = g_new
        if rows is not None and block is not None:
            g_cell = fdot(grid_weights(float(p[cell]), block.p_grid)[:, None], g_rows, 0)
        total += float(p[cell]) * float(g_cell[min(m, gain.k_max)])
    return total


def semantic_eig_reference(
    model: SemanticObservationModel,
    state: SemanticState,
    occupancy: ArrayLike,
    path: ArrayLike,
    radius: int,
    p_detect: float,
    n_samples: int,
    rng: np.random.Generator,
    requery_same_cell: bool = False,
    count: tuple[CountPrior, float] | None = None,
    visibility: Visibility | None = None,
) -> tuple[float, float]:
    """Brute-force joint Monte Carlo of eq. 17 for one path: (I_sem, standard error), bits.

    Samples everything the path's outcome depends on *jointly*: the true described values of
    every known candidate (from its fused belief), the occupancy of every unexplored cell the
    path sees (from the occupancy belief) and each new object's identity (target with
    probability π(∅)/(N − N_t), else a uniform non-matching distractor), then walks the path
    step by step with the real query policy — detection with p_d, no re-query from a cell
    (a revisit after a missed detection may query), a quality quantile shared by a view's
    attributes, one representative answer per attribute — fusing answers into Λ exactly as
    eq. 7 does, discovering new candidates jointly, and evaluates eq. 12 at the end.

    With `count` = (count prior, occupancy prior ρ₀) — the ``unknown`` count, `state` holding
    its `undiscovered` block — the end entropy is (C4) of `belief.count` with the block of
    each outcome's own discoveries, recomputed exactly: its discovered cells leave the
    Poisson-binomial of the open cells (`occupancy`, known candidates' cells excluded) and
    N_t grows by their number; at most n_max − N_t objects are sampled, and a new object is
    the target with probability 1/(Z − m + m_next + 1). The occupancy the path's empty looks
    would teach is not fed back (the decomposition leaves it to the spatial term too).

    With `visibility` (a known map) the camera images only candidates in line of sight.
    """
    p = np.asarray(occupancy, dtype=np.float64)
    pts = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    attrs = [model[a] for a in state.attributes]
    ks = [len(a.values) for a in attrs]
    known_cells = list(state.cells)
    seen_cells = sorted(_seen_cells(pts, p.shape, radius, visibility) - set(known_cells))
    slots = known_cells + seen_cells
    n_known, n_slots = len(known_cells), len(known_cells) + len(seen_cells)
    ns = n_samples
    every = np.array(list(itertools.product(*(range(k) for k in ks))), dtype=np.int64).reshape(
        -1, len(ks)
    )
    match = target_weights(every, state.targets)  # Π_a D_a(c_a); crisp: the target alone
    combos = every[match <= 0.0]
    fits, fit_p = every[match > 0.0], match[match > 0.0] / match.sum()
    z_now, y_now = odds_sums(state.odds(), state.n_total)
    block = state.undiscovered if count is not None else None
    if block is not None:
        z_now, y_now = float(state.odds().sum()) + block.m, y_now + block.c
    h_now = float(entropy_from_odds(z_now, y_now))
    rho = 1.0 / z_now if state.n_total > state.n_discovered else 0.0
    if block is not None:
        rho = 1.0 / (z_now - block.m + block.m_next + 1.0) if block.possible else 0.0

    exists = np.ones((ns, n_slots), dtype=bool)
    if seen_cells:
        occ = rng.random((ns, len(seen_cells))) < p[tuple(np.array(seen_cells).T)]
        # at most N − N_t objects remain undiscovered: drop the excess, in random order
        n_free = state.n_total - n_known
        order = np.argsort(rng.random(occ.shape), axis=1)
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(occ.shape[1])[None, :].repeat(ns, 0), axis=1)
        kept = np.cumsum(np.take_along_axis(occ, order, axis=1), axis=1) <= n_free
        exists[:, n_known:] = occ & np.take_along_axis(kept, rank, axis=1)
    truth = np.zeros((ns, n_slots, len(attrs)), dtype=np.int64)
    lam = [np.zeros((ns, n_slots, k)) for k in ks]
    for i in range(len(attrs)):
        if n_known:
            l0 = state.log_evidence[i]
            lam[i][:, :n_known] = l0[None]
            pk = np.exp(log_fused_distribution(l0))  # eq. 8
            cdf = np.cumsum(pk, axis=1)
            u = rng.random((ns, n_known))
            truth[:, :n_known, i] = (cdf[None, :, :-1] < u[..., None]).sum(axis=2)
    if seen_cells:
        is_target = rng.random((ns, len(seen_cells))) < rho
        pick = rng.integers(0, max(len(combos), 1), size=(ns, len(seen_cells)))
        target = (
            fits[rng.choice(len(fits), size=pick.shape, p=fit_p)]
            if len(fits) > 1
            else (np.broadcast_to(fits[0], (*pick.shape, len(ks))))
        )
        distractor = combos[pick] if len(combos) else target
        truth[:, n_known:] = np.where(is_target[..., None], target, distractor)
    discovered = np.zeros((ns, n_slots), dtype=bool)
    discovered[:, :n_known] = True
    queried = np.zeros((ns, n_slots, len(pts)), dtype=bool)
    slot_xy = np.array(slots, dtype=np.int64).reshape(-1, 2)
    hist = np.array(
        [
            [
                tuple(pos) in (state.queried_from[j] if j < n_known else frozenset())
                for pos in map(tuple, pts.tolist())
            ]
            for j in range(n_slots)
        ],
        dtype=bool,
    ).reshape(n_slots, len(pts))
    same_pos = (pts[:, None, :] == pts[None, :, :]).all(axis=-1)  # (T, T)
    for t, pos in enumerate(pts):
        in_view = _imaged(visibility, (int(pos[0]), int(pos[1])), slot_xy, radius)
        if not in_view.any():
            continue
        det = exists & in_view[None, :] & (rng.random((ns, n_slots)) < p_detect)
        if not requery_same_cell:
            before = (queried[:, :, :t] & same_pos[t, :t][None, None, :]).any(axis=2)
            det &= ~before & ~hist[None, :, t]
        if not det.any():
            continue
        u_q = rng.random(ns)
        for i, am in enumerate(attrs):
            b = np.minimum(
                np.searchsorted(np.cumsum(am.bin_probs), u_q, side="right"), am.n_bins - 1
            )
            s = rng.integers(0, am.n_samples, size=(ns, n_slots))
            q = am.answers[b[:, None], truth[:, :, i], s]  # (ns, slots, K)
            w = am.weights[b][:, None, None]
            lam[i] += np.where(det[..., None], w * np.log(np.maximum(q, EPS_Q)), 0.0)
        queried[:, :, t] = det
        discovered |= det
    z, y = odds_sums_batch(odds_from_log_evidence(lam, state.targets), state.n_total, discovered)
    if count is not None:
        m, c = _end_blocks(count, p, known_cells, seen_cells, discovered[:, n_known:])
        z = z - (state.n_total - discovered.sum(axis=1)) + m
        y = y + c
    gain = h_now - entropy_from_odds(z, y)
    return float(gain.mean()), float(gain.std(ddof=1) / math.sqrt(ns))


def _end_blocks(
    count: tuple[CountPrior, float],
    p: np.ndarray,
    known: list[Cell],
    seen: list[Cell],
    found: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per outcome (m, c) after its discoveries `found` (S, len(seen)): exact (C1)–(C4)."""
    prior, rho0 = count
    open_p = p.astype(np.float64).copy()
    for cx, cy in known:
        open_p[cx, cy] = 0.0
    k_max = max(prior.n_max - len(known), 0)
    rest = open_p.copy()
    for cx, cy in seen:
        rest[cx, cy] = 0.0
    pb = np.broadcast_to(poisson_binomial(rest, k_max), (found.shape[0], k_max + 1)).copy()
    for i, (cx, cy) in enumerate(seen):  # each outcome's seen cells that stayed open
        pc = np.where(found[:, i], 0.0, open_p[cx, cy])[:, None]
        shifted = np.concatenate([np.zeros((pb.shape[0], 1)), pb[:, :-1]], axis=1)
        pb = pb * (1.0 - pc) + shifted * pc
    n_t = len(known) + found.sum(axis=1)
    return undiscovered_mass_batch(prior, pb, n_t, rho0, p.size)
