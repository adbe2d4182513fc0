"""The per-plan gain tables of the EIG planner and the scores of every path they give.

`PlanTables` holds what one plan scores with: the flat per-level gain tables the prefix tree
indexes (`planning.tree`), and the known candidates' query-opportunity fields packed into
one integer per window cell. `PathScores` is the result: every move sequence's score and,
for inspection, one sequence's components and the opportunities it was scored with.

**Packed fields.** A path's query opportunities for known candidate i are summed along the
path as fields of one uint64 (each new position adds its `packed` entry): 3 bits per
candidate (the count m_i, 21 candidates), or with distance blur 6 bits, (m_near, m_far) as
the low and high 3 bits (10 candidates). Counts never exceed H <= 7, so fields never carry.
Lookup tables over 12 bits (four or two candidates) turn the fields into Σ_i G_i.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.numerics import argmax_first
from vlmsearch.planning.base import PlanResult
from vlmsearch.planning.paths import MOVE_OFFSETS, move_sequences
from vlmsearch.planning.tree import PathTree
from vlmsearch.world.grid import Cell

__all__ = [
    "CHUNK_BITS",
    "PlanTables",
    "chunk_tables",
    "field_bits",
    "max_tracked",
]

FloatArray = NDArray[np.float64]

#: Bits of the packed fields read per lookup table (4096 entries).
CHUNK_BITS = 12


def field_bits(by_distance: bool) -> int:
    """Bits per known candidate: a 3-bit count, or 3-bit near and far counts."""
    return 6 if by_distance else 3


def max_tracked(by_distance: bool) -> int:
    """Known candidates tracked per plan: as many fields as fit in 64 bits (21 or 10)."""
    return 64 // field_bits(by_distance)


@dataclass(frozen=True)
class PlanTables:
    """One plan's tables (`g_known` rows follow `tracked`)."""

    tree: PathTree
    t_sp: FloatArray  # flat tree.table_shape spatial marginal gains (unweighted)
    t_sem: FloatArray  # flat discovery marginal gains (unweighted)
    packed: NDArray[np.uint64]  # (L*L + 1,) packed valid-viewpoint fields of near candidates
    #: their gains per number of query opportunities: (n_k, H + 1), or by distance
    #: (n_k, H + 1, H + 1) over (m_near, m_far)
    g_known: FloatArray
    tracked: tuple[Cell, ...]  # the cells of those n_k candidates (field i is tracked[i])
    candidates: tuple[Cell, ...]  # every known candidate cell (not a possible discovery)
    origin: Cell  # grid cell of window cell (0, 0)
    shape: tuple[int, int]  # the grid
    #: (L*L + 1,) semantic gain added at each new position of a path (unweighted; the last
    #: slot, a revisit, 0): minus what a per-step query cap drops there; None without a cap
    t_step: FloatArray | None = None
    #: per level, the (F, 8^t) codes scored with on a known map with line of sight
    #: (`tree.sighted_codes`; a hidden look points at the sentinel slot past the table, where
    #: `t_sp` and `t_sem` hold an extra 0); None: the tree's own codes (the open grid)
    codes: tuple[NDArray[np.int32], ...] | None = None
    #: (8^H,) the move sequences a known map allows; None: those that stay on the grid
    feasible: NDArray[np.bool_] | None = None
    #: (W, H) the known map's free cells (walls hold no discovery); None: the open grid
    free: NDArray[np.bool_] | None = None

    @property
    def level_codes(self) -> tuple[NDArray[np.int32], ...]:
        """The per-level codes the paths are scored with (the tree's, or line-of-sight ones)."""
        if self.codes is not None:
            return self.codes
        return tuple(level.code for level in self.tree.levels)

    @property
    def bits(self) -> int:
        return field_bits(self.tree.by_distance)

    def field_gain(self, j: int, value: int) -> float:
        """G_j of candidate j's packed field value (its count, or near | far << 3)."""
        if self.tree.by_distance:
            return float(self.g_known[j, value & 7, (value >> 3) & 7])
        return float(self.g_known[j, value & 7])


def _field_tables(g_known: FloatArray, by_distance: bool) -> FloatArray:
    """(n_k, 2^bits) G_j per packed field value, counts past H clipped (never reached)."""
    n_k, width = g_known.shape[:2]
    idx = np.minimum(np.arange(8), width - 1)
    if not by_distance:
        padded = np.empty((n_k, 8))
        padded[:, :width] = g_known
        padded[:, width:] = g_known[:, -1:]
        return padded
    near, far = idx[None, :], idx[:, None]  # field value near + 8 far
    return g_known[:, near, far].reshape(n_k, 64)


def chunk_tables(g_known: FloatArray, by_distance: bool = False) -> list[FloatArray]:
    """Lookup tables summing G_j over the packed fields, `CHUNK_BITS` bits per table."""
    fields = _field_tables(g_known, by_distance)
    per = CHUNK_BITS // field_bits(by_distance)
    out = []
    for c in range(0, fields.shape[0], per):
        block = fields[c : c + per]
        table = np.zeros(1)
        for j in range(len(block)):  # field j is the j-th least significant field
            table = (block[j][:, None] + table[None, :]).ravel()
        out.append(table)
    return out


class PathScores:
    """All move sequences' scores from one plan (for inspection, tests and benchmarks).

    `score[s]` is α·I_sp + β·I_sem of sequence s (base-8 order of `paths.MOVE_OFFSETS`);
    `feasible[s]` says whether it stays on the grid (on a known map: whether every move is
    allowed, `world.floorplan.FloorPlan.move_table`); infeasible scores are meaningless.
    """

    def __init__(
        self,
        score: FloatArray,
        feasible: NDArray[np.bool_],
        horizon: int,
        tables: PlanTables,
    ) -> None:
        self.score = score
        self.feasible = feasible
        self.horizon = horizon
        self._tables = tables

    def best(self) -> int:
        """Index of the best feasible sequence; ties go to the lowest index.

        Scores are compared quantized (`numerics.argmax_first`): paths equal up to the last
        bits (a symmetric pair summed in another order, or a log evaluated by another SIMD
        level) tie, so the choice is the same on every machine.
        """
        return argmax_first(self.score, self.feasible)

    def plan_result(self, position: Cell, index: int, t0: float) -> PlanResult:
        """The `PlanResult` of sequence `index` from `position`: its first move, its path,
        (I_sp, I_sem), its score and the planning time since `t0` (`time.perf_counter`)."""
        i_sp, i_sem = self.components(index)
        offsets, _ = move_sequences(self.horizon)
        x0, y0 = position
        path = tuple((int(x0 + dx), int(y0 + dy)) for dx, dy in offsets[index].astype(np.int64))
        first = MOVE_OFFSETS[index // 8 ** (self.horizon - 1)]
        info = {
            "I_sp": i_sp,
            "I_sem": i_sem,
            "score": float(self.score[index]),
            "plan_ms": (time.perf_counter() - t0) * 1e3,
        }
        return PlanResult((int(first[0]), int(first[1])), path, info)

    @property
    def by_distance(self) -> bool:
        """Whether looks were counted by viewing distance (near / far; distance blur)."""
        return bool(self._tables.tree.by_distance)

    def components(self, index: int) -> tuple[float, float]:
        """(I_sp, I_sem) of one sequence, unweighted, in bits."""
        tabs = self._tables
        h = self.horizon
        i_sp = i_sem = 0.0
        m = 0
        codes = tabs.level_codes
        for t, level in enumerate(tabs.tree.levels, start=1):
            node = index // 8 ** (h - t)
            code = codes[t - 1][:, node]
            i_sp += float(tabs.t_sp[code].sum())
            i_sem += float(tabs.t_sem[code].sum())
            m += int(tabs.packed[level.pos_new[node]])
            if tabs.t_step is not None:
                i_sem += float(tabs.t_step[level.pos_new[node]])
        bits = tabs.bits
        for j in range(tabs.g_known.shape[0]):
            i_sem += tabs.field_gain(j, (m >> (bits * j)) & ((1 << bits) - 1))
        return i_sp, i_sem

    def _walk(self, index: int) -> tuple[dict[Cell, tuple[int, int]], dict[Cell, tuple[int, int]]]:
        """(known, new) opportunities of sequence `index` as (near, far) — (m, 0) unsplit."""
        tabs = self._tables
        tree = tabs.tree
        side = tree.side
        n_cells = side * side
        kinds = 3 if tree.by_distance else 2
        m = 0
        counts = np.zeros((kinds, n_cells), dtype=np.int64)
        codes = tabs.level_codes
        n_slots = int(np.prod(tree.table_shape))
        for t, level in enumerate(tree.levels, start=1):
            node = index // 8 ** (self.horizon - t)
            code = codes[t - 1][:, node].astype(np.int64)
            code = code[code < n_slots]  # a look the pose does not see (line of sight)
            kind = (code // n_cells) % kinds
            np.add.at(counts, (kind, code % n_cells), 1)
            m += int(tabs.packed[level.pos_new[node]])
        bits = tabs.bits
        known = {}
        for i, c in enumerate(tabs.tracked):
            f = (m >> (bits * i)) & ((1 << bits) - 1)
            known[c] = (f & 7, (f >> 3) & 7) if tree.by_distance else (f, 0)
        near = counts[1]
        far = counts[2] if tree.by_distance else np.zeros_like(near)
        skip = set(tabs.candidates)
        x0, y0 = tabs.origin
        new: dict[Cell, tuple[int, int]] = {}
        for w in np.nonzero(near + far)[0]:
            cell = (x0 + int(w) // side, y0 + int(w) % side)
            on_grid = 0 <= cell[0] < tabs.shape[0] and 0 <= cell[1] < tabs.shape[1]
            if on_grid and tabs.free is not None and not tabs.free[cell]:
                continue  # a wall: what a look there counts is worth nothing
            if on_grid and cell not in skip:
                new[cell] = (int(near[w]), int(far[w]))
        return known, new

    def opportunities(self, index: int) -> tuple[dict[Cell, int], dict[Cell, int]]:
        """Query opportunities sequence `index` is scored with (the episode's query policy).

        Returns (per tracked known candidate cell: m_j; per grid cell without a known
        candidate that some step could image as a discovery: m_c). Known candidates are
        tracked only with β > 0 (at most 21 — 10 with distance blur — the nearest valuable
        ones).
        """
        known, new = self._walk(index)
        return (
            {c: a + b for c, (a, b) in known.items()},
            {c: a + b for c, (a, b) in new.items()},
        )

    def opportunities_by_distance(
        self, index: int
    ) -> tuple[dict[Cell, tuple[int, int]], dict[Cell, tuple[int, int]]]:
        """As `opportunities`, split into (near, far): from the cell itself, and from 1 <=
        d <= R_img. Only for plans that count looks by distance (distance blur, β > 0)."""
        if not self.by_distance:
            raise ConfigError("this plan did not count looks by distance (no distance blur)")
        return self._walk(index)
