"""The information-theoretic planner: argmax over all H-step paths of α·I_sp + β·I_sem (eq. 15).

Receding horizon: every step all feasible paths from the robot are scored, the first move
of the best is executed, and the planner replans from the new cell. Ties go to the path
first in the base-8 order of `paths.MOVE_OFFSETS` (first move most significant), so the choice is
deterministic.

Scoring all 8^H paths at once uses the cached prefix tree (`planning.tree`). Per plan, a
gain table over (looks before, query opportunities before, new position?, window cell) is
built from the beliefs:

* α · Δ_sp — the exact expected entropy drop of one more look at a cell (eq. 13), or its
  Monte Carlo estimate (eq. 16) with ``spatial="mc"``;
* β · p_c · ΔG_new — the marginal discovery value of one more query opportunity at a cell
  without a known candidate (`planning.semantic_eig`);

and every tree level costs (2R+1)^2 gathers plus one parent → child add. Known candidates
add β · G_j(m_j), where m_j counts the path's query opportunities for candidate j (distinct
new positions within the camera's range R_img of it that it was not already queried from).
All m_j are tracked at once as 3-bit fields of one packed integer per path, and read back
through lookup tables over four candidates at a time. Only known candidates within
H + R_img of the robot can be imaged; if more than 21 are (a dense world), the 21 with the
largest gains are tracked.

Two sensor ranges (`config.SensorConfig`): spatial gains count looks over the detection
footprint (radius R), semantic gains count query opportunities over the camera's range
R_img = ``sensor.imaging_radius`` <= R, exactly as `env.SearchEnv` images and the agent
queries (a possible discovery outside R_img of every path position is worth nothing).

Distance blur (``AgentView.blur.distance_slope`` > 0, R_img >= 1, β > 0): opportunities are
counted as (near, far) — from the candidate's own cell, or from 1 <= d <= R_img — in the
tree's gain table and in 6-bit fields (`planning.path_scores`; at most 10 known candidates
tracked), and valued by the 2-D tables of `planning.semantic_gain`. With slope 0 the plan is
the one above, bit for bit.

Query policy (``AgentView.query_policy``, `planning.query_policy`): the per-answer semantic
tables count only the answers the policy would spend (``selective`` truncates them where the
marginal gain falls below τ) before they are thinned, and a per-step cap (``budget``) adds,
at every new position, minus the expected value of the looks it would drop there. Under
``every`` both are the identity: the plan is bit for bit the one above.

Known map (``AgentView.floor_plan``, issue 27; None or an open plan: everything above, bit
for bit). Motion: only the move sequences the map allows are feasible — every position
free, on the map, no diagonal between two walls (`FloorPlan.move_table`, checked level by
level down the tree). Line of sight, from THE visibility table (`world.visibility`): a
look at a cell counts only where the pose sees it (n_prev counts only the earlier looks
that saw it), and a query opportunity — for a known candidate (its packed field) or a
discovery (the tree's opportunity flag and m_prev) — only where the camera sees the
candidate within R_img; walls gain nothing (p = 0 is enforced on the window). Inside the
planning window this depends only on the window's free cells, so per window free mask
(cached, `map_window`): if no free pose a feasible path reaches has a free cell of its
footprint out of sight (straight walls at R = 1), the open-grid codes are exact and used
as they are; else `tree.sighted_codes` rewrites them (hidden looks point at a zero slot).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.count import grid_weights
from vlmsearch.belief.spatial import bernoulli_update, binary_entropy
from vlmsearch.errors import ConfigError
from vlmsearch.numerics import fdot, quantize
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.bnb import BNB_MAX_HORIZON, BnBResult, best_sequence
from vlmsearch.planning.distance_blur import DistanceBlur
from vlmsearch.planning.path_scores import (
    CHUNK_BITS,
    PathScores,
    PlanTables,
    chunk_tables,
    field_bits,
    max_tracked,
)
from vlmsearch.planning.paths import MAX_HORIZON, MOVE_OFFSETS, feasible_sequences
from vlmsearch.planning.query_policy import budget_window_losses, first_look
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.planning.spatial_eig import spatial_marginal_table
from vlmsearch.planning.tree import PathTree, path_tree, sighted_codes, window_feasible
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_offsets
from vlmsearch.world.visibility import visibility

__all__ = [
    "expected_entropy_table_mc",
]

FloatArray = NDArray[np.float64]

#: The path searches of `EIGPlanner` and the largest horizon each plans with.
SEARCHES = {"enumerate": MAX_HORIZON, "bnb": BNB_MAX_HORIZON}


def expected_entropy_table_mc(
    p: FloatArray,
    k_max: int,
    p_detect: float,
    p_false_alarm: float,
    n_samples: int,
    rng: np.random.Generator,
) -> FloatArray:
    """Monte Carlo E[h(p')] after k = 0..k_max looks per cell (eq. 16): (k_max + 1, *p.shape).

    The paper's rollout estimator factorized per cell: draw `n_samples` occupancies per cell
    and a detection sequence of k_max looks, run the Bayes updates, average the entropy after
    each prefix. One set of rollouts serves every path (common random numbers).
    """
    occ = rng.random((n_samples, *p.shape)) < p
    post = np.broadcast_to(p, occ.shape).astype(np.float64)
    out = np.empty((k_max + 1, *p.shape))
    out[0] = binary_entropy(post).mean(axis=0)
    for k in range(1, k_max + 1):
        u = rng.random(occ.shape)
        det = np.where(occ, u < p_detect, u < p_false_alarm)
        post = bernoulli_update(post, det, p_detect, p_false_alarm)
        out[k] = binary_entropy(post).mean(axis=0)
    return out


@lru_cache(maxsize=1024)
def _feasible_cached(clearance: tuple[int, int, int, int], horizon: int) -> NDArray[np.bool_]:
    """Feasibility mask from the start's clearance to each border (capped at H), cached."""
    left, down, right, up = clearance
    mask = feasible_sequences((left, down), horizon, (left + right + 1, down + up + 1))
    mask.flags.writeable = False
    return mask


def _feasible(position: tuple[int, int], shape: tuple[int, int], h: int) -> NDArray[np.bool_]:
    x, y = position
    w, hh = shape
    clearance = (min(x, h), min(y, h), min(w - 1 - x, h), min(hh - 1 - y, h))
    return _feasible_cached(clearance, h)


def _window(arr: NDArray[Any], origin: Cell, side: int) -> NDArray[Any]:
    """arr[ox : ox + side, oy : oy + side, ...], zero (False) where that leaves the array."""
    ox, oy = origin
    out = np.zeros((side, side, *arr.shape[2:]), dtype=arr.dtype)
    x_lo, y_lo = max(ox, 0), max(oy, 0)
    x_hi, y_hi = min(ox + side, arr.shape[0]), min(oy + side, arr.shape[1])
    if x_lo < x_hi and y_lo < y_hi:
        out[x_lo - ox : x_hi - ox, y_lo - oy : y_hi - oy] = arr[x_lo:x_hi, y_lo:y_hi]
    return out


def _padded(table: FloatArray) -> FloatArray:
    """`table` with the sentinel slot (0) a look out of sight points at."""
    return np.append(table, 0.0)


def _open_moves(origin: Cell, side: int, shape: tuple[int, int]) -> NDArray[np.bool_]:
    """(L*L, 8) the moves of `MOVE_OFFSETS` that stay on an open grid, per window cell."""
    gx = np.arange(side)[:, None] + origin[0]
    gy = np.arange(side)[None, :] + origin[1]
    out = np.empty((side, side, 8), dtype=bool)
    for m, (dx, dy) in enumerate(MOVE_OFFSETS):
        out[:, :, m] = (gx + dx >= 0) & (gx + dx < shape[0]) & (gy + dy >= 0) & (gy + dy < shape[1])
    return out.reshape(side * side, 8)


@dataclass(frozen=True)
class MapWindow:
    """What a known map changes in one plan: the planning window's walls and sight.

    free:      (L, L) free cells of the window (off the map: wall).
    view:      (L*L, F) footprint offsets each window pose sees (`world.visibility`, THE
               table; all False from a wall).
    feasible:  (8^H,) move sequences whose every move the map allows.
    codes:     line-of-sight tree codes (`tree.sighted_codes`), or None where no free pose a
               feasible path reaches has a free cell of its footprint out of sight — then
               the open-grid codes are exact (walls have p = 0 and hold no candidate).
    """

    free: NDArray[np.bool_]
    view: NDArray[np.bool_]
    feasible: NDArray[np.bool_]
    codes: tuple[NDArray[np.int32], ...] | None


#: Feasibility masks and line-of-sight codes per (tree, window free mask), least recently
#: used first; bounded by `_WINDOW_CACHE_BYTES` (a larger entry is not kept).
_WINDOW_CACHE: OrderedDict[tuple[object, ...], tuple[Any, ...]] = OrderedDict()
_WINDOW_CACHE_BYTES = 64 * 2**20


def _window_sight(
    plan: FloorPlan, origin: Cell, side: int, r: int
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(free (L, L), view (L*L, F)) of the planning window at `origin` (off the map: wall)."""
    free = _window(plan.free, origin, side)
    view = _window(visibility(plan, r).mask, origin, side).reshape(side * side, -1)
    return free, view


def _window_hidden(
    plan: FloorPlan,
    origin: Cell,
    side: int,
    r: int,
    free: NDArray[np.bool_],
    view: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """(L*L, F): free footprint cells of a free window pose that the pose does not see."""
    pad = _window(plan.free, (origin[0] - r, origin[1] - r), side + 2 * r)
    fov = footprint_offsets(r)
    geo = np.stack([pad[r + dx : r + dx + side, r + dy : r + dy + side] for dx, dy in fov], -1)
    hidden: NDArray[np.bool_] = geo.reshape(side * side, -1) & free.reshape(-1, 1) & ~view
    return hidden


def map_window(plan: FloorPlan, position: Cell, tree: PathTree) -> MapWindow:
    """The `MapWindow` of a plan from `position` on `plan` (cached per window free mask).

    Everything but `view` depends only on the window's free cells within H + R of the robot
    (visibility of a cell from a pose depends only on the cells between them; off the map
    is wall), so two windows with the same free mask share their feasibility and codes.
    """
    side, c0, r = tree.side, tree.centre, tree.radius
    x0, y0 = int(position[0]), int(position[1])
    origin = (x0 - c0, y0 - c0)
    free, view = _window_sight(plan, origin, side, r)
    key = (
        tree.horizon,
        r,
        tree.image_radius,
        tree.requery_same_cell,
        tree.by_distance,
        np.packbits(free).tobytes(),
    )
    hit = _WINDOW_CACHE.get(key)
    if hit is not None:
        _WINDOW_CACHE.move_to_end(key)
        return MapWindow(free, view, *hit)
    moves = _window(plan.move_table, origin, side).reshape(side * side, -1)
    feasible = window_feasible(tree, moves)
    hidden = _window_hidden(plan, origin, side, r, free, view)
    hidden_pose: NDArray[np.bool_] = np.asarray(hidden.any(axis=1))
    needed = any(
        bool((hidden_pose[lv.pos] & f).any()) for lv, f in zip(tree.levels, feasible, strict=True)
    )
    codes = sighted_codes(tree, view, hidden, feasible) if needed else None
    mask = feasible[-1]
    mask.flags.writeable = False
    entry = (mask, codes)
    size = mask.nbytes + sum(c.nbytes for c in codes or ())
    if size <= _WINDOW_CACHE_BYTES:
        _WINDOW_CACHE[key] = entry
        total = sum(e[0].nbytes + sum(c.nbytes for c in e[1] or ()) for e in _WINDOW_CACHE.values())
        while total > _WINDOW_CACHE_BYTES:
            _, old = _WINDOW_CACHE.popitem(last=False)
            total -= old[0].nbytes + sum(c.nbytes for c in old[1] or ())
    return MapWindow(free, view, mask, codes)


def weighting_key(prefix: str, params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
    """A weighted planner's study key ``PREFIX-ALPHA-BETA``, then ``-k=v`` for every other
    parameter set (`EIGPlanner`, `GlobalEIGPlanner`)."""
    extra = "".join(
        f"-{k}={v:g}" if isinstance(v, float) else f"-{k}={v}"
        for k, v in params.items()
        if k not in ("alpha", "beta")
    )
    return f"{prefix}-{full['alpha']:g}-{full['beta']:g}{extra}"


def weighting_label(name: str, params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
    """A weighted planner's label ``NAME (.5,.5)``, then ``, k=v`` for every other parameter
    set (`EIGPlanner`, `GlobalEIGPlanner`)."""
    short = [
        f"{x:g}"[1:] if f"{x:g}".startswith("0.") else f"{x:g}"
        for x in (float(full["alpha"]), float(full["beta"]))
    ]
    extra = "".join(f", {k}={v}" for k, v in params.items() if k not in ("alpha", "beta"))
    return f"{name} ({short[0]},{short[1]}{extra})"


@register_planner("eig")
class EIGPlanner:
    """Receding-horizon EIG planner of eq. 15.

    Parameters
    ----------
    alpha, beta:
        Weights of spatial and semantic EIG (both >= 0, not both 0).
    horizon:
        Path length H; None (always, in a run) reads the view's, the preset's
        ``search.horizon``. A value is for the planner used on its own (tests, benchmarks):
        a run's spec refuses ``horizon=`` (`planning.base.check_run_params`).
    spatial:
        "exact" (default, closed-form eq. 13) or "mc" (eq. 16 rollouts, `mc_samples` maps).
    semantic_samples:
        Monte Carlo samples of future VLM answers per candidate (common random numbers).
    search:
        "enumerate" (default): score all 8^H sequences through the prefix tree, H <= 7;
        "bnb": branch and bound over prefixes (`planning.bnb`), the same path and score
        wherever enumeration runs, H <= 10 (docs/long_horizon.md). A team's claim-aware
        twin (`planning.coordinated`) enumerates only.
    """

    name = "eig"
    #: Bare spec values fill these in order: ``eig:0.5:0.5`` = ``eig:alpha=0.5:beta=0.5``.
    spec_positional = ("alpha", "beta")

    @staticmethod
    def condition_key(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """Study key ``eig-ALPHA-BETA`` (then ``-k=v`` for any other parameter set)."""
        return weighting_key("eig", params, full)

    @staticmethod
    def condition_label(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """``Balanced (.5,.5)``, ``Spatial-EIG (1,0)``, ``Pure-Identity (0,1)``, else ``EIG``."""
        a, b = float(full["alpha"]), float(full["beta"])
        name = {(1.0, 0.0): "Spatial-EIG", (0.5, 0.5): "Balanced", (0.0, 1.0): "Pure-Identity"}
        return weighting_label(name.get((a, b), "EIG"), params, full)

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters and values (scikit-learn style)."""
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "horizon": self.horizon,
            "spatial": self.spatial,
            "mc_samples": self.mc_samples,
            "semantic_samples": self.semantic_samples,
            "search": self.search,
        }

    def __init__(
        self,
        alpha: float = 0.5,
        beta: float = 0.5,
        horizon: int | None = None,
        spatial: str = "exact",
        mc_samples: int = 64,
        semantic_samples: int = 2048,
        search: str = "enumerate",
    ) -> None:
        for label, v in (("alpha", alpha), ("beta", beta)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{label} must be a finite number >= 0, got {v!r}")
            if v < 0:
                raise ConfigError(f"{label} must be >= 0, got {v!r}")
        if alpha == 0 and beta == 0:
            raise ConfigError("alpha and beta cannot both be 0")
        if spatial not in ("exact", "mc"):
            raise ConfigError(f"spatial must be 'exact' or 'mc', got {spatial!r}")
        if search not in SEARCHES:
            raise ConfigError(f"search must be 'enumerate' or 'bnb', got {search!r}")
        top = SEARCHES[search]
        if horizon is not None and not (isinstance(horizon, int) and 1 <= horizon <= top):
            raise ConfigError(
                f"horizon must be an integer in [1, {top}] for search={search}, got {horizon!r}"
            )
        if mc_samples < 1 or semantic_samples < 2:
            raise ConfigError("mc_samples must be >= 1 and semantic_samples >= 2")
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.horizon = horizon
        self.spatial = spatial
        self.mc_samples = int(mc_samples)
        self.semantic_samples = int(semantic_samples)
        self.search = search
        self.reset()

    @property
    def max_horizon(self) -> int:
        """Largest H this planner plans with (`planning.base.check_horizon`)."""
        return SEARCHES[self.search]

    def reset(self) -> None:
        self._gain: SemanticGainModel | None = None
        self._gain_key: tuple[object, ...] | None = None
        self._sp_key: tuple[object, ...] | None = None
        self._sp_p: FloatArray | None = None
        self._sp_table: FloatArray | None = None
        #: the last plan's semantic state and thinned tables (read by `eig_global`)
        self._sem_last: tuple[Any, ...] | None = None

    # -- cached pieces ------------------------------------------------------------------------

    def _semantic_gain(
        self, view: AgentView, h: int, rng: np.random.Generator, distance: DistanceBlur | None
    ) -> SemanticGainModel:
        sem = view.semantic
        key: tuple[object, ...] = (
            id(view.observation_model),
            sem.described_attributes,
            sem.described_targets,
            h,
        )
        near_max = h if view.requery_same_cell else 1  # distinct positions: one own-cell look
        if distance is not None:
            key = (*key, distance.key, near_max)
        if self._gain is None or self._gain_key != key:
            self._gain = SemanticGainModel.create(
                view.observation_model,
                sem.described_attributes,
                sem.described_targets,
                k_max=h,
                rng=rng,
                n_samples=self.semantic_samples,
                distance=distance,
                near_max=None if distance is None else near_max,
            )
            self._gain_key = key
        return self._gain

    def _spatial_window(self, view: AgentView, h: int, pad: int) -> FloatArray:
        """(H, L, L) exact marginal spatial gains around the robot (changed cells recomputed)."""
        p = np.asarray(view.spatial.p, dtype=np.float64)
        p_d, p_fa = view.sensor.p_detect, view.sensor.p_false_alarm
        key = (p.shape, h, pad, p_d, p_fa)
        if self._sp_key != key or self._sp_p is None or self._sp_table is None:
            self._sp_table = np.zeros((h, p.shape[0] + 2 * pad, p.shape[1] + 2 * pad))
            self._sp_table[:, pad : -pad or None, pad : -pad or None] = spatial_marginal_table(
                p, h, p_d, p_fa
            )
            self._sp_p = p.copy()
            self._sp_key = key
        else:
            changed = np.nonzero(p != self._sp_p)
            if changed[0].size:
                vals = spatial_marginal_table(p[changed], h, p_d, p_fa)
                self._sp_table[:, changed[0] + pad, changed[1] + pad] = vals
                self._sp_p[changed] = p[changed]
        x0, y0 = view.position
        side = 2 * pad + 1
        return self._sp_table[:, x0 : x0 + side, y0 : y0 + side]

    # -- scoring ------------------------------------------------------------------------------

    def _tables(
        self,
        view: AgentView,
        h: int,
        rng: np.random.Generator,
        tree: PathTree | None = None,
        mw: MapWindow | None = None,
    ) -> PlanTables:
        """The plan's gain tables; `tree` and `mw` given (the branch-and-bound search): a
        tree without levels and the map window's free cells and sight (None: the open grid)."""
        r = int(view.sensor.radius)
        ri = int(view.sensor.imaging_radius)
        dist = DistanceBlur.from_config(view.blur, ri) if self.beta > 0 else None
        split = dist is not None
        plan = view.floor_plan
        if tree is None:
            tree = path_tree(h, r, bool(view.requery_same_cell), ri, by_distance=split)
            if plan is not None and not plan.is_open:  # walls: feasibility and line of sight
                self._check_plan(view)
                mw = map_window(plan, view.position, tree)
        side, c0 = tree.side, tree.centre
        n_cells = side * side
        x0, y0 = view.position
        p_d, p_fa = view.sensor.p_detect, view.sensor.p_false_alarm
        t_sp = np.zeros(tree.table_shape)
        t_sem = np.zeros(tree.table_shape)
        if self.alpha > 0:
            if self.spatial == "exact":
                d_sp = self._spatial_window(view, h, c0)
            else:
                win = np.pad(np.asarray(view.spatial.p, dtype=np.float64), c0)
                win = win[x0 : x0 + side, y0 : y0 + side]
                e = expected_entropy_table_mc(win, h, p_d, p_fa, self.mc_samples, rng)
                d_sp = e[:-1] - e[1:]
            if mw is not None:  # a wall is certainly empty: no look there gains anything
                d_sp = d_sp * mw.free
            t_sp += d_sp.reshape(h, *(1,) * (t_sp.ndim - 2), n_cells)
        packed = np.zeros(n_cells + 1, dtype=np.uint64)
        g_rows = np.zeros((0, h + 1, h + 1) if split else (0, h + 1))
        tracked: tuple[Cell, ...] = ()
        policy = view.query_policy
        t_step: FloatArray | None = None
        if self.beta > 0:
            gain = self._semantic_gain(view, h, rng, dist)
            state = SemanticState.from_belief(view.semantic, view.queried_from)
            # the looks the query policy would spend (identity for `every`), then thinned
            a_known, a_new = gain.gains_by_answers(state)
            a_known = policy.truncate(a_known, split)
            a_new = policy.truncate(a_new, split, discovery=True)
            g_known, g_new = gain.thin(a_known, a_new, p_d)
            disc = np.pad(np.asarray(view.spatial.p, dtype=np.float64), c0)
            disc = disc[x0 : x0 + side, y0 : y0 + side].copy()
            if mw is not None:
                disc *= mw.free
            rows: list[int] = []
            if state.cells:
                known = np.array(state.cells, dtype=np.int64).reshape(-1, 2)
                wx, wy = known[:, 0] - x0 + c0, known[:, 1] - y0 + c0
                inside = (wx >= 0) & (wx < side) & (wy >= 0) & (wy < side)
                disc[wx[inside], wy[inside]] = 0.0  # a known candidate is not a discovery
                reach = np.maximum(np.abs(known[:, 0] - x0), np.abs(known[:, 1] - y0)) <= h + ri
                rows = [j for j in np.flatnonzero(reach).tolist() if np.abs(g_known[j]).max() > 0]
            # an uncertain count: G_new depends on the cell's occupancy (`belief.count`), so
            # tables on a grid of it are interpolated per window cell; else one for all
            g_cells, weights = self._new_by_cell(gain, state, policy, split, p_d, disc)
            self._sem_last = (state, g_known, g_new, g_cells)
            if split:  # marginal value of one more near / far opportunity after (m_n, m_f)
                nn = tree.near_slots
                if g_cells is None:
                    d_near = (g_new[1:, :-1] - g_new[:-1, :-1])[None, :nn, :, None]
                    d_far = (g_new[:-1, 1:] - g_new[:-1, :-1])[None, :nn, :, None]
                else:
                    # Σ_g w[c, g] ΔG[g, a, b] -> (a, b, c), summed in a fixed order (no BLAS)
                    wt = weights.T[:, None, None, :]
                    d_near = fdot(wt, (g_cells[:, 1:, :-1] - g_cells[:, :-1, :-1])[..., None], 0)
                    d_far = fdot(wt, (g_cells[:, :-1, 1:] - g_cells[:, :-1, :-1])[..., None], 0)
                    d_near, d_far = d_near[None, :nn], d_far[None, :nn]
                t_sem[:, :, :, 1, :] += d_near * disc.reshape(1, 1, 1, -1)
                t_sem[:, :, :, 2, :] += d_far * disc.reshape(1, 1, 1, -1)
            else:
                if g_cells is None:
                    d_new = np.diff(g_new)[None, :, None]  # marginal value of the (m+1)-th
                else:
                    d_new = fdot(weights.T[:, None, :], np.diff(g_cells, axis=1)[..., None], 0)
                    d_new = d_new[None]  # (1, K, L*L); fixed-order sum over the grid (no BLAS)
                t_sem[:, :, 1, :] += d_new * disc.reshape(1, 1, -1)
            cap = max_tracked(split)
            if len(rows) > cap:  # keep the most valuable ones (as many fields as fit in 64 bits)
                top = quantize(np.abs(g_known[rows]).reshape(len(rows), -1).max(axis=1))
                rows = [rows[i] for i in np.argsort(-top, kind="stable")]
                rows = sorted(rows[:cap])
            if rows:
                g_rows = g_known[rows]
                tracked = tuple(state.cells[j] for j in rows)
                packed[:n_cells] = self._packed_fields(
                    view, state, rows, side, c0, ri, split, None if mw is None else mw.view, r
                )
            if policy.per_step is not None:  # a per-step cap: the looks it drops, per position
                lost = budget_window_losses(
                    int(policy.per_step),
                    first_look(a_known, split),
                    first_look(a_new, split),
                    state,
                    disc,
                    (x0 - c0, y0 - c0),
                    ri,
                    p_d,
                    bool(view.requery_same_cell),
                    None if mw is None else self._in_camera_view(mw.view, side, r, ri),
                )
                t_step = np.append(-lost, 0.0)  # the sentinel slot (a revisit) loses nothing
        flat_sp, flat_sem = t_sp.ravel(), t_sem.ravel()
        codes = None if mw is None else mw.codes
        if codes is not None:  # the sentinel slot a look out of sight points at
            flat_sp, flat_sem = np.append(flat_sp, 0.0), np.append(flat_sem, 0.0)
        return PlanTables(
            tree,
            flat_sp,
            flat_sem,
            packed,
            g_rows,
            tracked,
            tuple(view.semantic.candidate_ids),
            (x0 - c0, y0 - c0),
            view.shape,
            t_step,
            codes,
            None if mw is None else mw.feasible,
            None if plan is None or mw is None else plan.free,
        )

    @staticmethod
    def _check_plan(view: AgentView) -> None:
        plan = view.floor_plan
        if plan is not None and plan.shape != tuple(view.shape):
            raise ConfigError(f"floor plan {plan.shape} does not match the grid {view.shape}")

    @staticmethod
    def _new_by_cell(
        gain: SemanticGainModel,
        state: SemanticState,
        policy: Any,
        split: bool,
        p_d: float,
        disc: FloatArray,
    ) -> tuple[FloatArray | None, FloatArray]:
        """(thinned G_new per grid occupancy (G, ...), per-cell weights (L*L, G)) under an
        uncertain count; (None, empty) for a point mass."""
        rows = gain.new_gains_by_cell_p(state)
        block = state.undiscovered
        if rows is None or block is None:
            return None, np.zeros(0)
        rows = np.stack([policy.truncate(r, split, discovery=True) for r in rows])
        thinned = gain.thin(rows[:0], rows, p_d)[1]
        return thinned, grid_weights(disc.ravel(), block.p_grid)

    @staticmethod
    def _packed_fields(
        view: AgentView,
        state: SemanticState,
        rows: list[int],
        side: int,
        c0: int,
        ri: int,
        split: bool,
        seen: NDArray[np.bool_] | None = None,
        radius: int = 0,
    ) -> NDArray[np.uint64]:
        """(L*L,) packed viewpoint fields: window cells a tracked candidate is queried from.

        Field i of candidate rows[i] gets 1 at every window cell within R_img of it that it
        was not queried from (unless re-query) — by distance, in its near bits at its own cell
        and in its far bits (shifted by 3) elsewhere. On a known map (`seen`, the window's
        (L*L, F) visibility for sensor radius `radius`) only where the pose sees it.
        """
        x0, y0 = view.position
        bits = field_bits(split)
        packed = np.zeros(side * side, dtype=np.uint64)
        wx_ = np.arange(side)[:, None] - c0 + x0
        wy_ = np.arange(side)[None, :] - c0 + y0
        for i, j in enumerate(rows):
            cx, cy = state.cells[j]
            cheb = np.maximum(np.abs(wx_ - cx), np.abs(wy_ - cy))
            v = cheb <= ri
            if seen is not None:  # line of sight: the camera images only what the pose sees
                f = (cx - wx_ + radius) * (2 * radius + 1) + (cy - wy_ + radius)
                f = np.where(cheb <= radius, f, 0)
                rows_ = np.arange(side * side).reshape(side, side)
                v &= seen[rows_, f]
            if not view.requery_same_cell:
                for qx, qy in state.queried_from[j]:
                    ix, iy = qx - x0 + c0, qy - y0 + c0
                    if 0 <= ix < side and 0 <= iy < side:
                        v[ix, iy] = False
            field = v.ravel().astype(np.uint64)
            if split:  # far viewpoints count in the high 3 bits of the field
                far = (cheb > 0).ravel()
                field = np.where(far, field << np.uint64(3), field)
            packed += field << np.uint64(bits * i)
        return packed

    @staticmethod
    def _in_camera_view(
        seen: NDArray[np.bool_], side: int, radius: int, ri: int
    ) -> NDArray[np.bool_]:
        """(F_img, L, L): whether each window pose sees each camera offset (R_img order)."""
        fov = footprint_offsets(radius)
        keep = np.nonzero(np.abs(fov).max(axis=1) <= ri)[0]  # x-major in both radii
        return np.ascontiguousarray(seen[:, keep].T.reshape(len(keep), side, side))

    def score_paths(self, view: AgentView, rng: np.random.Generator) -> PathScores:
        """Score every move sequence from the robot's cell (eq. 15); infeasible ones are masked."""
        h = self.horizon if self.horizon is not None else int(view.horizon)
        if self.search != "enumerate":
            raise ConfigError("score_paths scores every path: it needs search='enumerate'")
        if h > MAX_HORIZON:
            raise ConfigError(
                f"H = {h} is out of range for the chosen search: enumeration plans up to "
                f"H = {MAX_HORIZON}; use eig:search=bnb (up to H = {BNB_MAX_HORIZON})"
            )
        tabs = self._tables(view, h, rng)
        flat = self.alpha * tabs.t_sp + self.beta * tabs.t_sem
        n_k = tabs.g_known.shape[0]
        score = np.zeros(1)
        m = np.zeros(1, dtype=np.uint64)
        step = None if tabs.t_step is None else self.beta * tabs.t_step
        for level, code in zip(tabs.tree.levels, tabs.level_codes, strict=True):
            contrib = flat.take(code[0])
            for f in range(1, code.shape[0]):
                contrib += flat.take(code[f])
            if step is not None:
                contrib += step.take(level.pos_new)
            score = (score[:, None] + contrib.reshape(-1, 8)).ravel()
            if n_k:
                m = (m[:, None] + tabs.packed.take(level.pos_new).reshape(-1, 8)).ravel()
        if n_k:
            mask = np.uint64((1 << CHUNK_BITS) - 1)
            tables = chunk_tables(self.beta * tabs.g_known, tabs.tree.by_distance)
            for c, table in enumerate(tables):
                score += table.take((m >> np.uint64(CHUNK_BITS * c)) & mask)
        feasible = (
            tabs.feasible if tabs.feasible is not None else _feasible(view.position, view.shape, h)
        )
        return PathScores(score, feasible, h, tabs)

    def search_best(
        self, view: AgentView, rng: np.random.Generator
    ) -> tuple[BnBResult, PlanTables]:
        """The best sequence by branch and bound (`planning.bnb`) and the plan's tables."""
        h = self.horizon if self.horizon is not None else int(view.horizon)
        if not 1 <= h <= BNB_MAX_HORIZON:
            raise ConfigError(
                f"H = {h} is out of range for the chosen search: bnb plans up to "
                f"H = {BNB_MAX_HORIZON}"
            )
        r = int(view.sensor.radius)
        ri = int(view.sensor.imaging_radius)
        split = self.beta > 0 and DistanceBlur.from_config(view.blur, ri) is not None
        tree = PathTree(h, r, bool(view.requery_same_cell), (), ri, split)  # no levels
        side, c0 = tree.side, tree.centre
        x0, y0 = view.position
        origin = (x0 - c0, y0 - c0)
        plan = view.floor_plan
        mw: MapWindow | None = None
        hidden: NDArray[np.bool_] | None = None
        if plan is not None and not plan.is_open:
            self._check_plan(view)
            free, seen = _window_sight(plan, origin, side, r)
            hidden = _window_hidden(plan, origin, side, r, free, seen)
            moves = _window(plan.move_table, origin, side).reshape(side * side, -1)
            mw = MapWindow(free, seen, np.ones(0, dtype=bool), None)
        else:
            moves = _open_moves(origin, side, (int(view.shape[0]), int(view.shape[1])))
        tabs = self._tables(view, h, rng, tree, mw)
        return best_sequence(tabs, self.alpha, self.beta, moves, hidden), tabs

    def _plan_bnb(self, view: AgentView, rng: np.random.Generator, t0: float) -> PlanResult:
        res, tabs = self.search_best(view, rng)
        if res.index is None:
            return PlanResult((0, 0), info={"plan_ms": (time.perf_counter() - t0) * 1e3})
        i_sp = i_sem = 0.0
        t_sp, t_sem = _padded(tabs.t_sp), _padded(tabs.t_sem)  # a hidden look: the sentinel
        for code, pn in zip(res.codes, res.pos_new, strict=True):  # as `PathScores.components`
            i_sp += float(t_sp[code].sum())
            i_sem += float(t_sem[code].sum())
            if tabs.t_step is not None:
                i_sem += float(tabs.t_step[pn])
        for j in range(tabs.g_known.shape[0]):
            c = res.counts[j]
            i_sem += float(
                tabs.g_known[j, c[0], c[1]] if tabs.tree.by_distance else tabs.g_known[j, c]
            )
        x0, y0 = view.position
        path = tuple((int(x0 + dx), int(y0 + dy)) for dx, dy in res.offsets)
        first = MOVE_OFFSETS[res.index // 8 ** (tabs.tree.horizon - 1)]
        info = {
            "I_sp": i_sp,
            "I_sem": i_sem,
            "score": res.score,
            "plan_ms": (time.perf_counter() - t0) * 1e3,
            "bnb_nodes": float(res.nodes),
        }
        return PlanResult((int(first[0]), int(first[1])), path, info)

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        if self.search == "bnb":
            return self._plan_bnb(view, rng, t0)
        scores = self.score_paths(view, rng)
        if not scores.feasible.any():
            return PlanResult((0, 0), info={"plan_ms": (time.perf_counter() - t0) * 1e3})
        return scores.plan_result(view.position, scores.best(), t0)
