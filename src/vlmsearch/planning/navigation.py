"""Travel on a known floor plan for the goal-seeking planners (coverage, frontier, greedy).

On a map (`AgentView.floor_plan` with walls) a planner heading for a goal cell takes the
first move of a shortest path on the free-cell motion graph (`FloorPlan.move_graph`, scipy
``csgraph``); distances are *numbers of moves*, so on the open grid they equal the Chebyshev
distance the planners use there (they keep their open-grid code, bit for bit).

**Distance field.** `hops_from(plan, cell)` runs ``scipy.sparse.csgraph.dijkstra`` (unweighted:
numbers of moves) from `cell` and caches the (W, H) field per map and cell. The motion
graph is symmetric (a move is feasible both ways), so a field *from* the goal is the
number of moves *to* it from every cell.

**The step** (`step_towards`): among the feasible moves from the robot's cell, one whose
end is fewest moves from the goal; ties go to the end nearest the goal in straight-line
distance (squared, in integers: exact), then to the first in `world.actions.MOVES` order —
so among shortest paths the robot heads straight at the goal (along a free column it
walks the column). Each step lowers the number of moves left by exactly one, so a robot
following it reaches any goal of its free region in that many steps. A distance field plus
an explicit tie-break is used instead of scipy's predecessor array, whose choice among
equal paths is an implementation detail.

**Shortest-path trees** (`shortest_path_tree`, for the macro-actions of ``eig-global``): one
``scipy.sparse.csgraph.breadth_first_order`` from the robot's cell gives every reachable
cell's number of moves and one shortest path to it (the BFS predecessors), cached per map
and cell. Which of several equal paths the tree holds is a function of the graph alone (its
CSR order), the same on every run; its paths are what a macro-action values and starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.csgraph import breadth_first_order, dijkstra

from vlmsearch.planning.base import AgentView
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility, visibility

__all__ = [
    "ShortestPathTree",
    "hops_from",
    "sensor_visibility",
    "shortest_path_tree",
    "step_towards",
    "walk",
    "walled_plan",
]

FloatArray = NDArray[np.float64]


def walled_plan(view: AgentView) -> FloorPlan | None:
    """The view's known map when it has walls; None on the open grid (given or not), where
    every planner keeps its open-grid code."""
    plan = view.floor_plan
    if plan is None or plan.is_open:
        return None
    return plan


def sensor_visibility(view: AgentView, plan: FloorPlan) -> Visibility:
    """THE visibility table of `plan` for the view's sensor radius (`world.visibility`)."""
    return visibility(plan, int(view.sensor.radius))


@lru_cache(maxsize=256)
def _hops(plan: FloorPlan, x: int, y: int) -> FloatArray:
    src = np.array([x * plan.shape[1] + y], dtype=np.int64)
    hops = np.asarray(dijkstra(plan.move_graph, directed=True, indices=src, unweighted=True)[0])
    hops = hops.astype(np.float64).reshape(plan.shape)
    hops.flags.writeable = False
    return hops


def hops_from(plan: FloorPlan, cell: Cell) -> FloatArray:
    """(W, H) number of feasible moves from `cell` to each cell of `plan` (inf: a wall or
    another free region). Cached per map and cell; read-only."""
    return _hops(plan, int(cell[0]), int(cell[1]))


def step_towards(plan: FloorPlan, position: Cell, goal: Cell) -> Cell:
    """The first move of a shortest path from `position` to `goal` (module docstring).

    (0, 0) when the robot is at the goal, the goal is unreachable, or no move is feasible.
    """
    x, y = int(position[0]), int(position[1])
    gx, gy = int(goal[0]), int(goal[1])
    if (x, y) == (gx, gy) or not plan.is_free((gx, gy)):
        return (0, 0)
    hops = hops_from(plan, (gx, gy))
    best: tuple[float, int] | None = None
    move: Cell = (0, 0)
    for dx, dy in plan.feasible_moves((x, y)):
        n = float(hops[x + dx, y + dy])
        if not math.isfinite(n):
            continue
        key = (n, (x + dx - gx) ** 2 + (y + dy - gy) ** 2)
        if best is None or key < best:
            best, move = key, (int(dx), int(dy))
    return move


def walk(plan: FloorPlan, start: Cell, goal: Cell) -> list[Cell]:
    """The cells a robot following `step_towards` passes from `start` to `goal` (start
    excluded, goal included; empty when already there or the goal is unreachable)."""
    pos = (int(start[0]), int(start[1]))
    g = (int(goal[0]), int(goal[1]))
    hops = hops_from(plan, g)
    n = hops[pos]
    if not math.isfinite(n):
        return []
    out: list[Cell] = []
    for _ in range(int(n)):
        dx, dy = step_towards(plan, pos, g)
        pos = (pos[0] + dx, pos[1] + dy)
        out.append(pos)
    return out


@dataclass(frozen=True, eq=False)
class ShortestPathTree:
    """Shortest paths (numbers of moves) from `root` to every cell of a plan it can reach.

    hops: (W, H) moves from `root` (inf: a wall or another free region), read-only.
    pred: (W·H,) BFS predecessor of each node (node ``x·H + y``) on its shortest path;
          negative for the root and for unreached nodes.
    order: the reached nodes in BFS order (non-decreasing `hops`).
    """

    root: Cell
    hops: FloatArray
    pred: NDArray[np.int32]
    order: NDArray[np.int32]

    @cached_property
    def rank(self) -> NDArray[np.int64]:
        """(W·H,) each node's position in `order` (BFS rank; int64 max for unreached nodes),
        read-only — the tie-break "first in BFS order" of `planning.macro`'s goals."""
        out = np.full(self.hops.size, np.iinfo(np.int64).max, dtype=np.int64)
        out[self.order] = np.arange(len(self.order))
        out.flags.writeable = False
        return out

    def path_to(self, goal: Cell) -> NDArray[np.int64]:
        """(L, 2) cells of the tree's shortest path from `root` to `goal`, root excluded,
        goal included (L = hops[goal]); empty for the root or an unreachable goal."""
        h = self.hops.shape[1]
        gx, gy = int(goal[0]), int(goal[1])
        if not math.isfinite(float(self.hops[gx, gy])):
            return np.zeros((0, 2), dtype=np.int64)
        root = self.root[0] * h + self.root[1]
        node, nodes = gx * h + gy, []
        pred = self.pred
        while node != root:
            nodes.append(node)
            node = int(pred[node])
        flat = np.array(nodes[::-1], dtype=np.int64)
        return np.stack([flat // h, flat % h], axis=1)


@lru_cache(maxsize=64)
def _tree(plan: FloorPlan, x: int, y: int) -> ShortestPathTree:
    w, h = plan.shape
    root = x * h + y
    order, pred = breadth_first_order(
        plan.move_graph, root, directed=True, return_predecessors=True
    )
    order = order.astype(np.int32)
    pred = pred.astype(np.int32)
    if plan.is_open:  # the open grid: the number of moves is the Chebyshev distance
        gx, gy = np.meshgrid(np.arange(w) - x, np.arange(h) - y, indexing="ij")
        hops = np.maximum(np.abs(gx), np.abs(gy)).astype(np.float64).ravel()
    else:
        # level by level: BFS order is level order, and the positions of the nodes'
        # predecessors in it never decrease, so level k + 1 starts at the first node whose
        # predecessor lies at or past the start of level k (one search per level)
        pos = np.empty(w * h, dtype=np.int64)
        pos[order] = np.arange(len(order))
        parent = pos[pred[order[1:]]]
        bounds = [0, 1]
        while bounds[-1] < len(order):
            bounds.append(1 + int(parent.searchsorted(bounds[-1])))
        sizes = np.diff(np.asarray(bounds))
        hops = np.full(w * h, np.inf)
        hops[order] = np.repeat(np.arange(len(sizes), dtype=np.float64), sizes)
    field: FloatArray = hops.reshape(w, h)
    for a in (field, pred, order):
        a.flags.writeable = False
    return ShortestPathTree((x, y), field, pred, order)


def shortest_path_tree(plan: FloorPlan, cell: Cell) -> ShortestPathTree:
    """The (cached) `ShortestPathTree` of `plan` from free `cell` (module docstring)."""
    return _tree(plan, int(cell[0]), int(cell[1]))
