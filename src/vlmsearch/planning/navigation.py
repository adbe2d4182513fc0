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
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.csgraph import dijkstra

from vlmsearch.planning.base import AgentView
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility, visibility

__all__ = [
    "hops_from",
    "sensor_visibility",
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
