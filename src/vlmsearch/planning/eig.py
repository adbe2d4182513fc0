"""The information-theoretic planner: argmax over all H-step paths of α·I_sp + β·I_sem (eq. 15).

Receding horizon: every step all feasible paths from the robot are scored, the first move
of the best is executed, and the planner replans from the new cell. Ties go to the path
first in the base-8 order of `paths.MOVES` (first move most significant), so the choice is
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
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.spatial import bernoulli_update, binary_entropy
from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView, Cell, PlanResult, register_planner
from vlmsearch.planning.paths import MAX_HORIZON, MOVES, feasible_sequences, move_sequences
from vlmsearch.planning.semantic_eig import SemanticGainModel, SemanticState
from vlmsearch.planning.spatial_eig import spatial_marginal_table
from vlmsearch.planning.tree import PathTree, path_tree

__all__ = ["EIGPlanner", "PathScores", "expected_entropy_table_mc"]

FloatArray = NDArray[np.float64]

_FIELD_BITS = 3  # one packed field per known candidate: counts 0..7 >= H
_CHUNK = 4  # candidates per lookup table (8^4 = 4096 entries)
_MAX_PACKED = 64 // _FIELD_BITS  # nearby known candidates tracked per plan (21)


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


@dataclass(frozen=True)
class _PlanTables:
    tree: PathTree
    t_sp: FloatArray  # flat (H, H, 2, L*L) spatial marginal gains (unweighted)
    t_sem: FloatArray  # flat discovery marginal gains (unweighted)
    packed: NDArray[np.uint64]  # (L*L + 1,) packed valid-viewpoint fields of near candidates
    g_known: FloatArray  # (n_k, H + 1) their gains per number of query opportunities
    tracked: tuple[Cell, ...]  # the cells of those n_k candidates (field i is tracked[i])
    candidates: tuple[Cell, ...]  # every known candidate cell (not a possible discovery)
    origin: Cell  # grid cell of window cell (0, 0)
    shape: tuple[int, int]  # the grid


def _chunk_tables(g_known: FloatArray) -> list[FloatArray]:
    """Lookup tables summing G_j over packed 3-bit fields, four candidates per table."""
    n_k, width = g_known.shape
    padded = np.empty((n_k, 1 << _FIELD_BITS))
    padded[:, :width] = g_known
    padded[:, width:] = g_known[:, -1:]
    out = []
    for c in range(0, n_k, _CHUNK):
        block = padded[c : c + _CHUNK]
        table = np.zeros(1)
        for j in range(len(block)):  # field j is the j-th least significant 3 bits
            table = (block[j][:, None] + table[None, :]).ravel()
        out.append(table)
    return out


class PathScores:
    """All move sequences' scores from one plan (for inspection, tests and benchmarks).

    `score[s]` is α·I_sp + β·I_sem of sequence s (base-8 order of `paths.MOVES`);
    `feasible[s]` says whether it stays on the grid.
    """

    def __init__(
        self,
        score: FloatArray,
        feasible: NDArray[np.bool_],
        horizon: int,
        tables: _PlanTables,
    ) -> None:
        self.score = score
        self.feasible = feasible
        self.horizon = horizon
        self._tables = tables

    def best(self) -> int:
        """Index of the best feasible sequence; ties go to the lowest index."""
        return int(np.argmax(np.where(self.feasible, self.score, -np.inf)))

    def components(self, index: int) -> tuple[float, float]:
        """(I_sp, I_sem) of one sequence, unweighted, in bits."""
        tabs = self._tables
        h = self.horizon
        i_sp = i_sem = 0.0
        m = 0
        for t, level in enumerate(tabs.tree.levels, start=1):
            node = index // 8 ** (h - t)
            code = level.code[:, node]
            i_sp += float(tabs.t_sp[code].sum())
            i_sem += float(tabs.t_sem[code].sum())
            m += int(tabs.packed[level.pos_new[node]])
        for j in range(tabs.g_known.shape[0]):
            i_sem += float(tabs.g_known[j, (m >> (_FIELD_BITS * j)) & 7])
        return i_sp, i_sem

    def opportunities(self, index: int) -> tuple[dict[Cell, int], dict[Cell, int]]:
        """Query opportunities sequence `index` is scored with (the episode's query policy).

        Returns (per tracked known candidate cell: m_j; per grid cell without a known
        candidate that some step could image as a discovery: m_c). Known candidates are
        tracked only with β > 0 (and at most 21, the nearest valuable ones).
        """
        tabs = self._tables
        tree = tabs.tree
        side = tree.side
        n_cells = side * side
        m = 0
        counts = np.zeros(n_cells, dtype=np.int64)
        for t, level in enumerate(tree.levels, start=1):
            node = index // 8 ** (self.horizon - t)
            code = level.code[:, node].astype(np.int64)
            chance = (code // n_cells) % 2 == 1
            np.add.at(counts, code[chance] % n_cells, 1)
            m += int(tabs.packed[level.pos_new[node]])
        known = {c: (m >> (_FIELD_BITS * i)) & 7 for i, c in enumerate(tabs.tracked)}
        skip = set(tabs.candidates)
        x0, y0 = tabs.origin
        new: dict[Cell, int] = {}
        for w in np.nonzero(counts)[0]:
            cell = (x0 + int(w) // side, y0 + int(w) % side)
            on_grid = 0 <= cell[0] < tabs.shape[0] and 0 <= cell[1] < tabs.shape[1]
            if on_grid and cell not in skip:
                new[cell] = int(counts[w])
        return known, new


@register_planner("eig")
class EIGPlanner:
    """Receding-horizon EIG planner of eq. 15.

    Parameters
    ----------
    alpha, beta:
        Weights of spatial and semantic EIG (both >= 0, not both 0).
    horizon:
        Path length H; None uses the agent's configured horizon.
    spatial:
        "exact" (default, closed-form eq. 13) or "mc" (eq. 16 rollouts, `mc_samples` maps).
    semantic_samples:
        Monte Carlo samples of future VLM answers per candidate (common random numbers).
    """

    name = "eig"
    #: Bare spec values fill these in order: ``eig:0.5:0.5`` = ``eig:alpha=0.5:beta=0.5``.
    spec_positional = ("alpha", "beta")

    @staticmethod
    def condition_key(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """Study key ``eig-ALPHA-BETA`` (then ``-k=v`` for any other parameter set)."""
        extra = "".join(
            f"-{k}={v:g}" if isinstance(v, float) else f"-{k}={v}"
            for k, v in params.items()
            if k not in ("alpha", "beta")
        )
        return f"eig-{full['alpha']:g}-{full['beta']:g}{extra}"

    @staticmethod
    def condition_label(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """``Balanced (.5,.5)``, ``Spatial-EIG (1,0)``, ``Pure-Identity (0,1)``, else ``EIG``."""
        a, b = float(full["alpha"]), float(full["beta"])
        name = {(1.0, 0.0): "Spatial-EIG", (0.5, 0.5): "Balanced", (0.0, 1.0): "Pure-Identity"}
        short = [f"{x:g}"[1:] if f"{x:g}".startswith("0.") else f"{x:g}" for x in (a, b)]
        extra = "".join(f", {k}={v}" for k, v in params.items() if k not in ("alpha", "beta"))
        return f"{name.get((a, b), 'EIG')} ({short[0]},{short[1]}{extra})"

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters and values (scikit-learn style)."""
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "horizon": self.horizon,
            "spatial": self.spatial,
            "mc_samples": self.mc_samples,
            "semantic_samples": self.semantic_samples,
        }

    def __init__(
        self,
        alpha: float = 0.5,
        beta: float = 0.5,
        horizon: int | None = None,
        spatial: str = "exact",
        mc_samples: int = 64,
        semantic_samples: int = 2048,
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
        if horizon is not None and not (isinstance(horizon, int) and 1 <= horizon <= MAX_HORIZON):
            raise ConfigError(f"horizon must be an integer in [1, {MAX_HORIZON}], got {horizon!r}")
        if mc_samples < 1 or semantic_samples < 2:
            raise ConfigError("mc_samples must be >= 1 and semantic_samples >= 2")
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.horizon = horizon
        self.spatial = spatial
        self.mc_samples = int(mc_samples)
        self.semantic_samples = int(semantic_samples)
        self.reset()

    def reset(self) -> None:
        self._gain: SemanticGainModel | None = None
        self._gain_key: tuple[object, ...] | None = None
        self._sp_key: tuple[object, ...] | None = None
        self._sp_p: FloatArray | None = None
        self._sp_table: FloatArray | None = None

    # -- cached pieces ------------------------------------------------------------------------

    def _semantic_gain(
        self, view: AgentView, h: int, rng: np.random.Generator
    ) -> SemanticGainModel:
        sem = view.semantic
        key = (id(view.observation_model), sem.described_attributes, sem.described_targets, h)
        if self._gain is None or self._gain_key != key:
            self._gain = SemanticGainModel.create(
                view.observation_model,
                sem.described_attributes,
                sem.described_targets,
                k_max=h,
                rng=rng,
                n_samples=self.semantic_samples,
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

    def _tables(self, view: AgentView, h: int, rng: np.random.Generator) -> _PlanTables:
        r = int(view.sensor.radius)
        ri = int(view.sensor.imaging_radius)
        tree = path_tree(h, r, bool(view.requery_same_cell), ri)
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
            t_sp += d_sp.reshape(h, 1, 1, n_cells)
        packed = np.zeros(n_cells + 1, dtype=np.uint64)
        g_rows = np.zeros((0, h + 1))
        tracked: tuple[Cell, ...] = ()
        if self.beta > 0:
            gain = self._semantic_gain(view, h, rng)
            state = SemanticState.from_belief(view.semantic, view.queried_from)
            g_known, g_new = gain.tables(state, p_d)
            disc = np.pad(np.asarray(view.spatial.p, dtype=np.float64), c0)
            disc = disc[x0 : x0 + side, y0 : y0 + side].copy()
            rows = []
            for j, (cx, cy) in enumerate(state.cells):
                wx, wy = cx - x0 + c0, cy - y0 + c0
                if 0 <= wx < side and 0 <= wy < side:
                    disc[wx, wy] = 0.0  # a known candidate is not a discovery
                if max(abs(cx - x0), abs(cy - y0)) <= h + ri and np.abs(g_known[j]).max() > 0:
                    rows.append(j)
            d_new = np.diff(g_new)  # (h,) marginal value of the (m+1)-th opportunity
            t_sem[:, :, 1, :] += d_new[None, :, None] * disc.reshape(1, 1, -1)
            if len(rows) > _MAX_PACKED:  # keep the most valuable ones (3 bits each in 64)
                rows = sorted(rows, key=lambda j: -float(np.abs(g_known[j]).max()))
                rows = sorted(rows[:_MAX_PACKED])
            if rows:
                g_rows = g_known[rows]
                tracked = tuple(state.cells[j] for j in rows)
                wx_ = np.arange(side)[:, None] - c0 + x0
                wy_ = np.arange(side)[None, :] - c0 + y0
                for i, j in enumerate(rows):
                    cx, cy = state.cells[j]
                    v = (np.abs(wx_ - cx) <= ri) & (np.abs(wy_ - cy) <= ri)
                    if not view.requery_same_cell:
                        for qx, qy in state.queried_from[j]:
                            ix, iy = qx - x0 + c0, qy - y0 + c0
                            if 0 <= ix < side and 0 <= iy < side:
                                v[ix, iy] = False
                    packed[:n_cells] += v.ravel().astype(np.uint64) << np.uint64(_FIELD_BITS * i)
        return _PlanTables(
            tree,
            t_sp.ravel(),
            t_sem.ravel(),
            packed,
            g_rows,
            tracked,
            tuple(view.semantic.candidate_ids),
            (x0 - c0, y0 - c0),
            view.shape,
        )

    def score_paths(self, view: AgentView, rng: np.random.Generator) -> PathScores:
        """Score every move sequence from the robot's cell (eq. 15); infeasible ones are masked."""
        h = self.horizon if self.horizon is not None else int(view.horizon)
        if h > MAX_HORIZON:
            raise ConfigError(f"the EIG planner enumerates paths up to H = {MAX_HORIZON}")
        tabs = self._tables(view, h, rng)
        flat = self.alpha * tabs.t_sp + self.beta * tabs.t_sem
        n_k = tabs.g_known.shape[0]
        score = np.zeros(1)
        m = np.zeros(1, dtype=np.uint64)
        for level in tabs.tree.levels:
            code = level.code
            contrib = flat.take(code[0])
            for f in range(1, code.shape[0]):
                contrib += flat.take(code[f])
            score = (score[:, None] + contrib.reshape(-1, 8)).ravel()
            if n_k:
                m = (m[:, None] + tabs.packed.take(level.pos_new).reshape(-1, 8)).ravel()
        if n_k:
            for c, table in enumerate(_chunk_tables(self.beta * tabs.g_known)):
                shift = np.uint64(_FIELD_BITS * _CHUNK * c)
                score += table.take((m >> shift) & np.uint64((1 << (_FIELD_BITS * _CHUNK)) - 1))
        return PathScores(score, _feasible(view.position, view.shape, h), h, tabs)

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        scores = self.score_paths(view, rng)
        if not scores.feasible.any():
            return PlanResult((0, 0), info={"plan_ms": (time.perf_counter() - t0) * 1e3})
        best = scores.best()
        i_sp, i_sem = scores.components(best)
        offsets, _ = move_sequences(scores.horizon)
        rel = offsets[best].astype(np.int64)
        path = tuple((int(view.position[0] + dx), int(view.position[1] + dy)) for dx, dy in rel)
        first = MOVES[best // 8 ** (scores.horizon - 1)]
        info = {
            "I_sp": i_sp,
            "I_sem": i_sem,
            "score": float(scores.score[best]),
            "plan_ms": (time.perf_counter() - t0) * 1e3,
        }
        return PlanResult((int(first[0]), int(first[1])), path, info)
