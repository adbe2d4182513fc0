"""Exact best path by branch and bound over move prefixes: enumeration's answer, H up to 10.

`best_sequence` returns the move sequence `EIGPlanner.score_paths` + `PathScores.best` would
pick — the same index, the same float score — without scoring all 8^H sequences: a depth-
first search over prefixes, in blocks of up to `BLOCK` nodes, children evaluated 8 at a
time with the per-plan gain table of `planning.tree` (codes computed from each prefix's
own positions instead of read from the cached tree), and a subtree pruned when an
admissible upper bound on its best score cannot beat the incumbent (docs/long_horizon.md).

Exactness: a prefix's partial score is summed in enumeration's order (level by level, the
footprint cells in order, then the per-step cap term, then the known candidates' lookup
chunks), so a leaf's score is bit for bit the enumerated one; leaves and bounds are
compared quantized (`numerics.quantize`) and ties go to the lowest sequence index.
Memory is O(H · 8 · BLOCK) nodes, never 8^H.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.numerics import quantize
from vlmsearch.planning.path_scores import CHUNK_BITS, PlanTables, field_bits
from vlmsearch.planning.paths import MOVE_OFFSETS
from vlmsearch.world.sensor import footprint_offsets

__all__ = ["BNB_MAX_HORIZON", "BnBResult", "best_sequence"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Largest horizon of the branch-and-bound search (sequence indices stay below 2^30).
BNB_MAX_HORIZON = 10
#: Nodes per block: children of one block are evaluated together (8 · BLOCK at most).
BLOCK = 2048
#: Slack added to every bound before it is quantized: far above the rounding error of a
#: sum of a few hundred float64 terms, far below one quantum (2^-24).
_SLACK = 1e-9


@dataclass(frozen=True)
class BnBResult:
    """The best feasible sequence (None: no feasible one) and what the search did."""

    index: int | None
    score: float
    offsets: NDArray[np.int64]  # (H, 2) positions after each move, relative to the start
    codes: tuple[NDArray[np.int64], ...]  # per step, the (F,) table slots of the path's looks
    pos_new: NDArray[np.int64]  # (H,) window cell of each step where it is new, else L*L
    counts: NDArray[np.int64]  # (n_k,) or (n_k, 2): the known candidates' opportunity counts
    nodes: int  # prefixes evaluated (children generated)


@dataclass
class _Block:
    """Prefixes of one depth t (rows), everything their children's scores need."""

    hist: NDArray[np.int16]  # (P, t, 2) positions after each move, relative to the start
    query: NDArray[np.bool_]  # (P, t) whether step s was a query step (first visit / requery)
    score: FloatArray  # (P,) partial score, summed in enumeration's order
    index: IntArray  # (P,) base-8 prefix index
    counts: NDArray[np.int16]  # (P, n_k[, 2]) known candidates' opportunity counts
    bound: FloatArray  # (P,) upper bound on any completion's score (+inf at the root)

    def take(self, rows: IntArray) -> _Block:
        return _Block(
            self.hist[rows],
            self.query[rows],
            self.score[rows],
            self.index[rows],
            self.counts[rows],
            self.bound[rows],
        )

    @property
    def depth(self) -> int:
        return int(self.hist.shape[1])


class _Search:
    """One plan's tables, bounds and search state."""

    def __init__(
        self,
        tabs: PlanTables,
        alpha: float,
        beta: float,
        moves: NDArray[np.bool_],
        hidden: NDArray[np.bool_] | None,
    ) -> None:
        tree = tabs.tree
        self.h = tree.horizon
        self.r, self.ri = tree.radius, tree.image_radius
        self.requery = tree.requery_same_cell
        self.split = tree.by_distance
        self.side, self.c0 = tree.side, tree.centre
        self.n_cells = n_cells = self.side * self.side
        self.nn = tree.near_slots
        self.sentinel = int(np.prod(tree.table_shape))
        self.fov = footprint_offsets(self.r).astype(np.int64)  # (F, 2)
        cheb = np.abs(self.fov).max(axis=1)
        self.imaged = cheb <= self.ri
        self.at_cell = cheb == 0
        self.flat = alpha * tabs.t_sp + beta * tabs.t_sem  # enumeration's expression
        if hidden is not None:  # the sentinel slot a look out of sight points at
            self.flat = np.append(self.flat, 0.0)
        self.step = None if tabs.t_step is None else beta * tabs.t_step
        self.moves = moves  # (L*L, 8) allowed moves per window cell
        self.hidden = hidden  # (L*L, F) free footprint cells out of sight, or None
        # known candidates: per window cell the +1 of each field (near / far by distance)
        self.bits = field_bits(self.split)
        self.g = beta * tabs.g_known  # what `chunk_tables` sums
        self.n_k = n_k = self.g.shape[0]
        packed = tabs.packed.astype(np.uint64)
        sh = np.arange(n_k, dtype=np.uint64) * np.uint64(self.bits)
        inc = ((packed[:, None] >> sh[None]) & np.uint64(7)).astype(np.int16)
        if self.split:
            far = ((packed[:, None] >> (sh[None] + np.uint64(3))) & np.uint64(7)).astype(np.int16)
            inc = np.stack([inc, far], axis=-1)  # (L*L + 1, n_k, 2)
        self.inc = inc
        self.per_chunk = CHUNK_BITS // self.bits
        cells = np.array(tabs.tracked, dtype=np.int64).reshape(-1, 2)
        self.known_win = cells - np.asarray(tabs.origin, dtype=np.int64)  # window coordinates
        self.known_max = self._known_bounds()
        self._code_tables()
        self.future, self.future_known = self._future_bounds(n_cells)

    def _code_tables(self) -> None:
        """The tree's codes (`planning.tree`) as sums over a prefix's earlier steps.

        A look's slot is (n_prev, m_prev, opportunity) — by distance (n_prev, near m_prev, far
        m_prev, kind) — so its flat code is the code with no earlier look plus, per earlier
        step, that step's strides: one n_prev if it saw the cell, one m_prev (near or far)
        if it also queried it. Those depend only on the earlier step's displacement d from
        this one, whether it was a query step, and the footprint cell f: `look_code[2d + q,
        f]`. `look_offset[d, f]` is the cell's footprint index from the earlier pose (for
        line of sight); `base_code[f]` and `opp_code[f]` the code's rest.
        """
        h, r, ri, n = self.h, self.r, self.ri, self.n_cells
        span = 2 * h + 1
        g = np.arange(span) - h
        disp = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 1, 2)  # (D, 1, 2)
        rel = self.fov[None] - disp  # the cell relative to the earlier pose: (D, F, 2)
        cheb = np.abs(rel).max(axis=2)
        sees = cheb <= r
        queried = cheb <= ri
        if self.split:
            n_stride, near_stride, far_stride = self.nn * h * 3, h * 3, 3
            near = cheb == 0
            q_inc = queried * np.where(near, near_stride, far_stride)
            opp = np.where(self.imaged, np.where(self.at_cell, 1, 2), 0)
        else:
            n_stride = 2 * h
            q_inc = queried * 2
            opp = self.imaged.astype(np.int64)
        look = np.stack([sees * n_stride, sees * n_stride + q_inc], axis=1)  # (D, 2, F)
        self.look_code = (look.reshape(-1, len(self.fov)) * n).astype(np.int64)
        self.look_offset = np.where(sees, (rel[..., 0] + r) * (2 * r + 1) + (rel[..., 1] + r), 0)
        self.base_code = (self.fov[:, 0] * self.side + self.fov[:, 1]).astype(np.int64)
        self.opp_code = (opp * n).astype(np.int64)

    # -- bounds -------------------------------------------------------------------------------

    def _known_bounds(self) -> FloatArray:
        """M[j, counts..., a]: the largest G_j reachable from `counts` with a more opportunities.

        Counts only grow, by at most one per step, so the known term of any completion is at
        most Σ_j M[j, m_j, a_j] (a_j: the steps that could still image candidate j).
        """
        h, g = self.h, self.g
        out = np.empty((*g.shape, h + 1))
        cur = g.copy()
        out[..., 0] = cur
        for a in range(1, h + 1):
            nxt = cur.copy()
            if self.split:
                nxt[:, :-1, :] = np.maximum(nxt[:, :-1, :], cur[:, 1:, :])
                nxt[:, :, :-1] = np.maximum(nxt[:, :, :-1], cur[:, :, 1:])
            else:
                nxt[:, :-1] = np.maximum(nxt[:, :-1], cur[:, 1:])
            cur = np.maximum(cur, nxt)
            out[..., a] = cur
        return out

    def _known_steps(self) -> FloatArray:
        """(L*L + 1,): an upper bound on what one step at each window cell adds to the known
        candidates' term: Σ_j (its opportunities there) · max(0, largest increment of G_j)."""
        if not self.n_k:
            return np.zeros(self.n_cells + 1)
        g = self.g
        if self.split:
            d_near = np.diff(g, axis=1).reshape(self.n_k, -1).max(axis=1)
            d_far = np.diff(g, axis=2).reshape(self.n_k, -1).max(axis=1)
            inc = self.inc.astype(np.float64)
            per = inc[..., 0] * np.maximum(d_near, 0.0) + inc[..., 1] * np.maximum(d_far, 0.0)
        else:
            d = np.diff(g, axis=1).max(axis=1)
            per = self.inc.astype(np.float64) * np.maximum(d, 0.0)
        return np.asarray(per.sum(axis=1))

    def _future_bounds(self, n_cells: int) -> tuple[FloatArray, FloatArray]:
        """(W, W_k)[k, p, i]: upper bounds on the gain of k more steps after a step at window
        cell p reached by move i (i = 8: p is the first step, no step before it); W_k also
        bounds what those steps add to the known candidates' term.

        A look at a cell is worth at most the largest table entry with as many earlier looks
        or more: `b[n]` for a look at a cell the last two steps saw n times (n_prev >= n
        whatever else the path did); a hidden cell is worth 0 (the sentinel); a step's cap
        term at most max(0, ·); a known candidate's opportunity at most the largest
        increment of its G_j. The best k-step chain of such per-step bounds is a max-plus
        recursion over the window's allowed moves, with the last two positions as its state
        — no assumption that gains shrink with looks.
        """
        h, side, fov, r = self.h, self.side, self.fov, self.r
        body = self.flat[: self.sentinel].reshape(h, -1, n_cells)
        b = np.zeros((3, n_cells + 1))  # the last slot: a cell off the window
        for n in range(min(h, 3)):
            b[n, :n_cells] = np.maximum(body[n:].max(axis=(0, 1)), 0.0)
        smax = np.zeros(n_cells)
        if self.step is not None:
            smax = np.maximum(self.step[:n_cells], 0.0)
        kstep = self._known_steps()[:n_cells]
        moves = np.vstack([MOVE_OFFSETS, [[0, 0]]])  # move 8: "no step before"
        px, py = np.divmod(np.arange(n_cells), side)
        # axes: (p, i, m, f): step before p (a = p - move i), next step q = p + move m, cell c
        qx = px[:, None, None, None] + MOVE_OFFSETS[None, None, :, 0, None]
        qy = py[:, None, None, None] + MOVE_OFFSETS[None, None, :, 1, None]
        ok = (qx[..., 0] >= 0) & (qx[..., 0] < side) & (qy[..., 0] >= 0) & (qy[..., 0] < side)
        ok = ok & self.moves[:, None, :]  # (p, 1, m)
        cx, cy = qx + fov[None, None, None, :, 0], qy + fov[None, None, None, :, 1]
        inside = (cx >= 0) & (cx < side) & (cy >= 0) & (cy < side)
        c = np.where(inside, cx * side + cy, n_cells)  # (p, 1, m, f)

        def seen_from(sx: IntArray, sy: IntArray) -> NDArray[np.bool_]:
            ox, oy = cx - sx, cy - sy
            seen = (np.abs(ox) <= r) & (np.abs(oy) <= r)
            seen &= (sx >= 0) & (sx < side) & (sy >= 0) & (sy < side)
            if self.hidden is not None:
                o = np.where(seen, (ox + r) * (2 * r + 1) + (oy + r), 0)
                s_w = np.clip(sx * side + sy, 0, n_cells - 1)
                seen &= ~self.hidden[s_w, o]
            return seen

        ax = px[:, None, None, None] - moves[None, :, None, None, 0]
        ay = py[:, None, None, None] - moves[None, :, None, None, 1]
        looks = seen_from(px[:, None, None, None], py[:, None, None, None]).astype(np.int64)
        looks = looks + seen_from(ax, ay) * (np.arange(9) < 8)[None, :, None, None]  # (p,i,m,f)
        val = b[looks, c]
        if self.hidden is not None:
            q = np.where(ok, qx[..., 0] * side + qy[..., 0], 0)  # (p, 1, m)
            val = np.where(self.hidden[q][:, :, :, :], 0.0, val)
        q = np.clip(qx[..., 0] * side + qy[..., 0], 0, n_cells - 1)  # (p, 1, m)
        w = val.sum(axis=3) + smax[q]
        w = np.where(ok, w, -np.inf)  # (p, i, m)
        wk = w + kstep[q]
        nbr = q[:, 0, :]  # (L*L, 8); off the window: w is -inf there
        out = np.zeros((2, h, n_cells, 9))
        for tab, weight in ((0, w), (1, wk)):
            for k in range(1, h):
                nxt = out[tab, k - 1][nbr, np.arange(8)[None, :]]  # W[k-1] at (q, m)
                out[tab, k] = (weight + nxt[:, None, :]).max(axis=2)
        return out[0], out[1]

    def bound(
        self,
        score: FloatArray,
        pos: IntArray,
        move: IntArray,
        counts: NDArray[np.int16],
        rem: int,
    ) -> FloatArray:
        """Upper bound on every completion of prefixes ending at window cells `pos`, reached
        by `move` (8: the prefix is one step long)."""
        ub = score + self.future[rem][pos, move]
        if self.n_k:
            px, py = np.divmod(pos, self.side)
            d = np.maximum(
                np.abs(px[:, None] - self.known_win[None, :, 0]),
                np.abs(py[:, None] - self.known_win[None, :, 1]),
            )
            first = np.maximum(d - self.ri, 1)  # the first step that could image it
            avail = np.clip(rem - first + 1, 0, rem)
            j = np.arange(self.n_k)[None, :]
            c = counts.astype(np.int64)
            if self.split:
                vals = self.known_max[j, c[..., 0], c[..., 1], avail]
                now = self.g[j, c[..., 0], c[..., 1]]
            else:
                vals = self.known_max[j, c, avail]
                now = self.g[j, c]
            # the smaller of: each candidate's best reachable G_j on its own, and the best
            # chain of steps valued with the known candidates' increments
            ub = np.minimum(
                ub + vals.sum(axis=1), score + self.future_known[rem][pos, move] + now.sum(axis=1)
            )
        return ub + _SLACK * (1.0 + np.abs(ub))

    # -- children -----------------------------------------------------------------------------

    def root(self) -> _Block:
        k_shape = (1, self.n_k, 2) if self.split else (1, self.n_k)
        return _Block(
            np.zeros((1, 0, 2), dtype=np.int16),
            np.zeros((1, 0), dtype=bool),
            np.zeros(1),
            np.zeros(1, dtype=np.int64),
            np.zeros(k_shape, dtype=np.int16),
            np.full(1, np.inf),
        )

    def _win(self, xy: NDArray[np.int64]) -> NDArray[np.int64]:
        return (xy[..., 0] + self.c0) * self.side + (xy[..., 1] + self.c0)

    def expand(
        self, blk: _Block, keep_codes: bool = False
    ) -> tuple[_Block, NDArray[np.int64], NDArray[np.int64] | None, NDArray[np.int64]]:
        """The feasible children of `blk`: (children, their window cells, their (C, F) codes
        if asked, their pos_new), scored exactly as the tree scores them."""
        t = blk.depth
        last = blk.hist[:, -1].astype(np.int64) if t else np.zeros((len(blk.score), 2), np.int64)
        ok = self.moves[self._win(last)]  # (P, 8)
        parent, move = np.nonzero(ok)
        pos = last[parent] + MOVE_OFFSETS[move]  # (C, 2)
        qprev = blk.query[parent]  # (C, t)
        pos_w = self._win(pos)
        code = self.base_code[None, :] + pos_w[:, None]  # (C, F): no earlier look, no query
        if t:
            span = 2 * self.h + 1
            disp = blk.hist[parent].astype(np.int64) - pos[:, None, :] + self.h  # (C, t, 2)
            didx = disp[..., 0] * span + disp[..., 1]  # earlier step relative to this one
            if not self.requery:
                new = ~(didx == self.h * span + self.h).any(axis=1)
            else:
                new = np.ones(len(pos), dtype=bool)
            inc = self.look_code[didx * 2 + qprev]  # (C, t, F): what each earlier step adds
            if self.hidden is not None:  # an earlier look out of its sight adds nothing
                a_w = self._win(blk.hist[parent].astype(np.int64))
                inc = inc * ~self.hidden[a_w[..., None], self.look_offset[didx]]
            code = code + inc.sum(axis=1)
        else:
            new = np.ones(len(pos), dtype=bool)
        code = code + np.where(new[:, None], self.opp_code[None, :], 0)
        if self.hidden is not None:
            code = np.where(self.hidden[pos_w], self.sentinel, code)
        code_t = np.ascontiguousarray(code.T)
        flat = self.flat
        contrib = flat.take(code_t[0])
        for f in range(1, code_t.shape[0]):
            contrib += flat.take(code_t[f])
        pos_new = np.where(new, pos_w, self.n_cells)
        if self.step is not None:
            contrib += self.step.take(pos_new)
        score = blk.score[parent] + contrib
        counts = blk.counts[parent]
        if self.n_k:
            counts = counts + self.inc[pos_new]
        hist = np.concatenate([blk.hist[parent], pos[:, None, :].astype(np.int16)], axis=1)
        query = np.concatenate([qprev, new[:, None]], axis=1)
        index = blk.index[parent] * 8 + move
        rem = self.h - t - 1
        last = move if t else np.full(len(move), 8)
        bound = self.bound(score, pos_w, last, counts, rem) if rem else score
        child = _Block(hist, query, score, index, counts, bound)
        return child, pos_w, (code if keep_codes else None), pos_new

    def finish(self, blk: _Block) -> FloatArray:
        """Full scores of leaves: their partial score plus the known candidates' chunks,
        summed as `chunk_tables` + `score_paths` sum them."""
        score = blk.score.copy()
        if not self.n_k:
            return score
        c = blk.counts.astype(np.int64)
        for lo in range(0, self.n_k, self.per_chunk):
            val = np.zeros(len(score))
            for j in range(lo, min(lo + self.per_chunk, self.n_k)):
                g = self.g[j, c[:, j, 0], c[:, j, 1]] if self.split else self.g[j, c[:, j]]
                val = g + val
            score += val
        return score


def best_sequence(
    tabs: PlanTables,
    alpha: float,
    beta: float,
    moves: NDArray[np.bool_],
    hidden: NDArray[np.bool_] | None = None,
) -> BnBResult:
    """The best feasible move sequence of one plan (enumeration's `PathScores.best`).

    tabs:   the plan's tables (`EIGPlanner._tables`; the tree's levels are not read).
    moves:  (L*L, 8) the moves allowed from each window cell (on the grid / the map).
    hidden: (L*L, F) free footprint cells a pose does not see (a known map), or None.
    """
    s = _Search(tabs, alpha, beta, moves, hidden)
    h = s.h
    best_q, best_i = -np.inf, -1
    best_score = -np.inf
    nodes = 0
    stack = [s.root()]
    while stack:
        blk = stack.pop()
        t = blk.depth
        if t:  # the incumbent may have improved since this block was pushed
            keep = _alive(blk, best_q, best_i, h)
            if not keep.any():
                continue
            if not keep.all():
                blk = blk.take(np.nonzero(keep)[0])
        child, _, _, _ = s.expand(blk)
        nodes += len(child.score)
        if not len(child.score):
            continue
        if t + 1 == h:
            final = s.finish(child)
            q = quantize(final)
            top = q.max()
            i = int(child.index[q == top].min())
            if top > best_q or (top == best_q and i < best_i):
                best_q, best_i = float(top), i
                best_score = float(final[np.nonzero(child.index == i)[0][0]])
            continue
        keep = _alive(child, best_q, best_i, h)
        rows = np.nonzero(keep)[0]
        if not rows.size:
            continue
        order = rows[np.argsort(-quantize(child.bound[rows]), kind="stable")]
        chunks = [order[b : b + BLOCK] for b in range(0, len(order), BLOCK)]
        for c in reversed(chunks):  # the most promising block on top
            stack.append(child.take(c))
    if best_i < 0:
        return BnBResult(
            None,
            -np.inf,
            np.zeros((0, 2), np.int64),
            (),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            nodes,
        )
    return _trace(s, best_i, best_score, nodes)


def _alive(blk: _Block, best_q: float, best_i: int, h: int) -> NDArray[np.bool_]:
    """Prefixes whose subtree may still hold a better path than the incumbent (ties: a lower
    index wins, and a subtree's lowest index is its prefix's followed by zeros)."""
    ub = quantize(blk.bound)
    first = blk.index * 8 ** (h - blk.depth)
    return (ub > best_q) | ((ub == best_q) & (first < best_i))


def _trace(s: _Search, index: int, score: float, nodes: int) -> BnBResult:
    """Walk sequence `index` once more for its positions, codes and counts."""
    h = s.h
    digits = [(index // 8 ** (h - 1 - t)) % 8 for t in range(h)]
    blk = s.root()
    codes, pos_new = [], []
    for d in digits:
        child, _, code, pn = s.expand(blk, keep_codes=True)
        row = np.nonzero(child.index == blk.index[0] * 8 + d)[0]
        assert row.size == 1 and code is not None
        r = int(row[0])
        codes.append(code[r])
        pos_new.append(int(pn[r]))
        blk = child.take(row)
    return BnBResult(
        index,
        score,
        blk.hist[0].astype(np.int64),
        tuple(codes),
        np.array(pos_new, dtype=np.int64),
        blk.counts[0].astype(np.int64),
        nodes,
    )
