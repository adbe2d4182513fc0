"""Travel on a known floor plan for the goal-seeking planners (coverage, frontier, greedy).

On a map (`AgentView.floor_plan` with walls) a planner heading for a goal cell takes the
first move of a shortest path on the free-cell motion graph (`FloorPlan.move_graph`, scipy
``csgraph``); distances are *numbers of moves*, so on the open grid they equal the Chebyshev
distance the planners use there (they keep their open-grid code, bit for bit).

**Distance fields.** `distance_fields(plan, cell)` runs ``scipy.sparse.csgraph.dijkstra``
from `cell` twice — unweighted (moves) and weighted (path length, 1 per orthogonal and
√2 per diagonal step) — and caches the two (W, H) fields per map and cell. The motion
graph is symmetric (a move is feasible both ways), so a field *from* the goal is the
distance *to* it from every cell.

**The step** (`step_towards`): among the feasible moves from the robot's cell, the one whose
end is fewest moves from the goal; ties go to the shorter remaining length (quantized, so a
tie never depends on summation order), then to the first in `world.actions.MOVES` order.
Each step lowers the number of moves left by exactly one, so a robot following it reaches
any goal of its free region in that many steps. A distance field plus an explicit tie-break
is used instead of scipy's predecessor array, whose choice among equal paths is an
implementation detail.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.csgraph import dijkstra

from vlmsearch.numerics import quantize
from vlmsearch.planning.base import AgentView
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility, visibility

__all__ = [
    "distance_fields",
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


@lru_cache(maxsize=128)
def _fields(plan: FloorPlan, x: int, y: int) -> tuple[FloatArray, FloatArray]:
    node = x * plan.shape[1] + y
    graph = plan.move_graph
    src = np.array([node], dtype=np.int64)
    hops = np.asarray(dijkstra(graph, directed=True, indices=src, unweighted=True)[0])
    length = np.asarray(dijkstra(graph, directed=True, indices=src)[0])
    hops = hops.astype(np.float64).reshape(plan.shape)
    length = length.astype(np.float64).reshape(plan.shape)
    hops.flags.writeable = False
    length.flags.writeable = False
    return hops, length


def distance_fields(plan: FloorPlan, cell: Cell) -> tuple[FloatArray, FloatArray]:
    """(moves, length) from `cell` to every cell of `plan`, each (W, H); inf where no path
    (a wall, another free region). Cached per map and cell; read-only."""
    return _fields(plan, int(cell[0]), int(cell[1]))


def hops_from(plan: FloorPlan, cell: Cell) -> FloatArray:
    """(W, H) number of feasible moves from `cell` to each cell (inf: unreachable)."""
    return distance_fields(plan, cell)[0]


def step_towards(plan: FloorPlan, position: Cell, goal: Cell) -> Cell:
    """The first move of a shortest path from `position` to `goal` (module docstring).

    (0, 0) when the robot is at the goal, the goal is unreachable, or no move is feasible.
    """
    x, y = int(position[0]), int(position[1])
    gx, gy = int(goal[0]), int(goal[1])
    if (x, y) == (gx, gy) or not plan.is_free((gx, gy)):
        return (0, 0)
    hops, length = distance_fields(plan, (gx, gy))
    best: tuple[float, float] | None = None
    move: Cell = (0, 0)
    for dx, dy in plan.feasible_moves((x, y)):
        n = hops[x + dx, y + dy]
        if not math.isfinite(n):
            continue
        step = math.sqrt(2.0) if dx and dy else 1.0
        key = (float(n), float(quantize(step + length[x + dx, y + dy])))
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
