"""Baselines from the field: a VLFM-style frontier planner on a value map, and a greedy one.

**`frontier`** follows the frontier-plus-value-map family (VLFM, Yokoyama et al. 2024; CoW,
Gadre et al. 2023; ApexNav): the VLM evidence is fused into a value map over cells, the
robot goes to the frontier with the best value, and it re-inspects a promising detection
until its confidence passes the stopping threshold (here the shared stopping rule, eq. 18,
declares). On our grid:

* value map V (`frontier_value_map`): a discovered candidate's cell holds its compatibility
  μ_j (eq. 9); a cell the robot has not seen yet holds the prior value v0 (default: the
  compatibility of an object without evidence, eq. 9 at Λ = 0, i.e. Π_a 1/K_a over the
  described attributes — 1/27 for the paper's description); a seen cell without a
  candidate holds 0;
* frontier cells: unseen cells 8-adjacent to a seen one (every unseen cell before anything
  is seen). "Seen" is the union of the occupancy footprints of the positions the planner
  has been asked to plan from (the planner keeps them; `reset` forgets);
* decision: when the most compatible candidate has μ > ``relook`` (default v0: the evidence
  favours it over an unexplored cell) and a viewpoint from which it has not been imaged
  yet (within the camera's range, not the robot's cell) lies within ``reach`` moves, step
  towards the nearest such
  viewpoint: the camera images it again and its next answer sharpens π. Otherwise step
  towards the frontier cell of largest value, ties to the nearest (Chebyshev), then to
  the first in x-major order. With nothing left to explore it re-looks at the most
  compatible candidate with any unused viewpoint, else moves at random.

**`greedy`** always heads for the single cell whose value per step of travel is largest,
value(c) / (1 + d(r, c)): a non-candidate cell's undiscovered mass p_c (its occupancy
probability, eq. 3–5), or a candidate's identity uncertainty h(π_j) in bits (binary entropy
of "j is the target", eq. 10) at any of its unused viewpoints. It is myopic by design: no
path, no expectation over observations.

Both are deterministic given the view (and the positions seen so far); ties break by order.

**On a floor plan** (`AgentView.floor_plan` with walls; the open grid keeps the code above,
bit for bit): "seen" is the union of the cells *in view* (`world.visibility`, line of
sight) from the positions planned from, and only free cells can be unseen, so a wall is
never a frontier; an unused viewpoint of a candidate is a free cell from which the camera
images it (in view, within R_img). Every distance is the number of feasible moves on the
map (`planning.navigation`: csgraph shortest paths; it is the Chebyshev distance on the
open grid), a goal the robot cannot reach is never chosen, and the robot travels to its
goal along a shortest path on the motion graph (ties by a fixed rule). On a connected free
region the frontier is empty only when every free cell has been seen.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.spatial import binary_entropy
from vlmsearch.errors import ConfigError
from vlmsearch.numerics import argmax_first, argsort_desc, quantize
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.navigation import hops_from, sensor_visibility, step_towards, walled_plan
from vlmsearch.planning.paths import feasible_moves
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_cells

__all__ = [
    "frontier_cells",
    "frontier_value_map",
    "unused_viewpoints",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _unit(x: float, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ConfigError(f"{what} must be a number in [0, 1], got {x!r}")
    if not 0.0 <= float(x) <= 1.0:
        raise ConfigError(f"{what} must be in [0, 1], got {x!r}")
    return float(x)


def frontier_value_map(
    seen: BoolArray, candidates: list[Cell], mu: FloatArray, prior_value: float
) -> FloatArray:
    """VLFM-style value map over cells: μ_j (eq. 9) at candidate j's cell, `prior_value` at
    unseen cells, 0 at seen cells without a candidate. Shape of `seen` (W, H)."""
    value = np.where(seen, 0.0, float(prior_value))
    for c, m in zip(candidates, mu, strict=True):
        value[c[0], c[1]] = float(m)
    return value


def frontier_cells(seen: BoolArray, free: BoolArray | None = None) -> BoolArray:
    """Unseen cells 8-adjacent to a seen cell (all unseen cells when nothing is seen);
    with a map's `free` mask, only free cells count, seen or unseen (a wall is never a
    frontier, nor does it make its neighbours one)."""
    if free is not None:
        return frontier_cells(seen & free) & free
    if not seen.any():
        return ~seen
    pad = np.pad(seen, 1)
    w, h = seen.shape
    near = np.zeros_like(seen)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            near |= pad[1 + dx : 1 + dx + w, 1 + dy : 1 + dy + h]
    return near & ~seen


def unused_viewpoints(view: AgentView, cell: Cell) -> list[Cell]:
    """Robot cells within the camera's range of `cell` it has not been imaged from yet
    (every one under ``requery_same_cell``), the robot's own cell excluded, x-major order."""
    r = view.sensor.imaging_radius
    used = frozenset() if view.requery_same_cell else view.queried_from.get(cell, frozenset())
    x, y = int(cell[0]), int(cell[1])
    w, h = view.shape
    span = range(-r, r + 1)  # `footprint_cells` in Python: called per candidate and step
    out = [(x + a, y + b) for a in span if 0 <= x + a < w for b in span if 0 <= y + b < h]
    plan = walled_plan(view)
    if plan is not None:  # on a map: a free cell from which the camera images `cell`
        vis = sensor_visibility(view, plan)
        out = [v for v in out if vis.images(v, cell, r)]
    return [c for c in out if c not in used and c != view.position]


def _cheb(a: Cell, b: Cell) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def _step_towards(pos: Cell, goal: Cell) -> Cell:
    return (int(np.sign(goal[0] - pos[0])), int(np.sign(goal[1] - pos[1])))


def _random_move(view: AgentView, rng: np.random.Generator) -> PlanResult:
    plan = walled_plan(view)
    if plan is not None:
        options = plan.feasible_moves(view.position)
        if not options:
            return PlanResult((0, 0))
        return PlanResult(options[int(rng.integers(len(options)))], info={"mode": 2.0})
    moves = feasible_moves(view.position, view.shape)
    if len(moves) == 0:
        return PlanResult((0, 0))
    m = moves[int(rng.integers(len(moves)))]
    return PlanResult((int(m[0]), int(m[1])), info={"mode": 2.0})


def _go(view: AgentView, goal: Cell, mode: float, value: float) -> PlanResult:
    plan = walled_plan(view)
    if plan is None:
        move = _step_towards(view.position, goal)
    else:  # the first move of a shortest path on the map
        move = step_towards(plan, view.position, goal)
    info = {"goal_x": float(goal[0]), "goal_y": float(goal[1]), "mode": mode, "value": value}
    return PlanResult(move, info=info)


class _SeenCells:
    """The union of the sensor footprints the planner has planned from (reset per episode);
    on a map, of the cells in view (the visibility table)."""

    def __init__(self) -> None:
        self.seen: BoolArray | None = None

    def mark(self, view: AgentView) -> BoolArray:
        if self.seen is None or self.seen.shape != view.shape:
            self.seen = np.zeros(view.shape, dtype=bool)
        plan = walled_plan(view)
        if plan is None:
            cells = footprint_cells(view.position, view.shape, view.sensor.radius)
        else:
            cells = sensor_visibility(view, plan).cells(view.position)
        self.seen[cells[:, 0], cells[:, 1]] = True
        return self.seen


def _moves_to(view: AgentView, plan: FloorPlan | None) -> FloatArray | None:
    """On a map, the number of moves from the robot to every cell (inf: unreachable)."""
    return None if plan is None else hops_from(plan, view.position)


@register_planner("frontier")
class FrontierPlanner:
    """VLFM-style frontier exploration on a value map with re-looks (see the module doc).

    prior_value: value v0 of an unseen cell (default None: the zero-evidence compatibility
                 Π_a 1/K_a of the described attributes).
    relook:      re-look at the most compatible candidate once its μ exceeds this
                 (default None: v0).
    reach:       largest number of moves to a re-look viewpoint (default 5, the paper's H).
    """

    name = "frontier"
    display_name = "Frontier (VLFM-style)"

    def __init__(
        self, prior_value: float | None = None, relook: float | None = None, reach: int = 5
    ) -> None:
        self.prior_value = (
            None if prior_value is None else _unit(prior_value, "frontier prior_value")
        )
        self.relook = None if relook is None else _unit(relook, "frontier relook")
        if isinstance(reach, bool) or int(reach) != reach or int(reach) < 1:
            raise ConfigError(f"frontier reach must be an integer >= 1, got {reach!r}")
        self.reach = int(reach)
        self.reset()

    def reset(self) -> None:
        self._seen = _SeenCells()

    def _prior(self, view: AgentView) -> float:
        if self.prior_value is not None:
            return self.prior_value
        sem = view.semantic
        return float(np.prod([1.0 / sem.vocabulary[a].k for a in sem.described_attributes]))

    def _relook_goal(
        self, view: AgentView, reach: float, moves: FloatArray | None = None
    ) -> tuple[Cell, float] | None:
        sem = view.semantic
        if sem.n_discovered == 0:
            return None
        ids = sem.candidate_ids
        mu = sem.compatibilities()
        order = argsort_desc(mu)  # quantized, ties by index (`numerics`)
        best = float(mu[order[0]])
        best_q = quantize(best)
        if best <= (self._prior(view) if self.relook is None else self.relook):
            return None

        def dist(v: Cell) -> float:  # moves on a map; Chebyshev on the open grid
            return float(_cheb(view.position, v)) if moves is None else float(moves[v])

        for j in order:
            if quantize(mu[j]) < best_q:
                break  # only the most compatible candidate(s)
            vps = [v for v in unused_viewpoints(view, ids[int(j)]) if dist(v) <= reach]
            if vps:
                return min(vps, key=dist), best
        return None

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        if view.shape[0] * view.shape[1] == 1:
            return PlanResult((0, 0))
        plan = walled_plan(view)
        moves = _moves_to(view, plan)
        seen = self._seen.mark(view)
        relook = self._relook_goal(view, self.reach, moves)
        if relook is not None:
            return _go(view, relook[0], 1.0, relook[1])
        sem = view.semantic
        value = frontier_value_map(
            seen, list(sem.candidate_ids), sem.compatibilities(), self._prior(view)
        )
        if plan is None:
            front = frontier_cells(seen)
        else:  # free cells only, and only those the robot can reach
            front = frontier_cells(seen, plan.free) & np.isfinite(moves)  # type: ignore[arg-type]
        if front.any():
            xs, ys = np.nonzero(front)
            vals = value[xs, ys]
            q = quantize(vals)
            top = q == q.max()
            x0, y0 = view.position
            if moves is None:
                dist = np.maximum(np.abs(xs - x0), np.abs(ys - y0))
            else:
                dist = moves[xs, ys].astype(np.int64)
            dist = np.where(top, dist, np.iinfo(np.int64).max)
            k = int(np.argmin(dist))  # first of the nearest best (x-major order)
            return _go(view, (int(xs[k]), int(ys[k])), 0.0, float(vals[k]))
        far = float(view.shape[0] + view.shape[1]) if moves is None else math.inf
        anywhere = self._relook_goal(view, far, moves)
        if anywhere is not None:
            return _go(view, anywhere[0], 1.0, anywhere[1])
        return _random_move(view, rng)


@register_planner("greedy")
class GreedyPlanner:
    """Head for the cell of largest value per step of travel (see the module doc)."""

    name = "greedy"

    def reset(self) -> None:
        pass

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        w, h = view.shape
        if w * h == 1:
            return PlanResult((0, 0))
        plan = walled_plan(view)
        value = np.asarray(view.spatial.probabilities, dtype=np.float64).copy()
        sem = view.semantic
        ids, pi, _ = sem.posterior()
        for c in ids:
            value[c[0], c[1]] = 0.0  # a known object's cell holds no undiscovered mass
        for c, u in zip(
            ids, binary_entropy(np.asarray(pi, dtype=np.float64)).tolist(), strict=True
        ):
            for v in unused_viewpoints(view, c):
                value[v[0], v[1]] = max(value[v[0], v[1]], u)
        x0, y0 = view.position
        value[x0, y0] = -1.0  # the robot must move
        if plan is None:
            gx, gy = np.meshgrid(np.arange(w), np.arange(h), indexing="ij")
            score = value / (1.0 + np.maximum(np.abs(gx - x0), np.abs(gy - y0)))
        else:  # moves on the map; a wall or a cell out of reach is worth nothing
            moves = hops_from(plan, view.position)
            reach = np.isfinite(moves)
            value = np.where(reach, value, 0.0)
            value[x0, y0] = -1.0
            score = value / (1.0 + np.where(reach, moves, 0.0))
        k = argmax_first(score.ravel())  # quantized; ties: first in x-major order
        goal = (k // h, k % h)
        if score.flat[k] <= 0.0:
            return _random_move(view, rng)
        return _go(view, goal, 0.0, float(value[goal[0], goal[1]]))
