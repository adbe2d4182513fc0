"""Baseline planners of the paper's study (§V-B): Random and deterministic Coverage.

`random` picks a uniformly random feasible 8-connected move each step. `coverage` sweeps a
boustrophedon (lawnmower) whose lanes are spaced by the field-of-view width 2R + 1, so the
sweep sees every cell once; it starts from the pattern end nearest the start cell, walks
there greedily, and after finishing sweeps back the other way, forever.

**On a floor plan** (`AgentView.floor_plan` with walls; the open grid keeps the code above,
bit for bit): `random` draws among `FloorPlan.feasible_moves` (same order, one draw).
`coverage` sweeps the same lane columns over the *free* cells of the robot's region: each
lane visits the ends of its free runs (shrunk by R_img as on the open grid) in boustrophedon
order, and consecutive waypoints are joined by shortest paths on the motion graph
(`planning.navigation`). The route is then completed so the first sweep images every free
cell of the region: walking the route (start leg included) with the same steps the robot
will take, the first free cell (x-major) the camera never sees along it — through the
visibility table, within R_img — is inserted where it lengthens the route least (cheapest
insertion in numbers of moves, ties to the earliest place), until none is left. Every
inserted cell is stood on, so this ends after at most one insertion per free cell.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.navigation import (
    hops_from,
    sensor_visibility,
    step_towards,
    walk,
    walled_plan,
)
from vlmsearch.planning.paths import feasible_moves
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility

__all__: list[str] = []

BoolArray = NDArray[np.bool_]


@register_planner("random")
class RandomPlanner:
    """Uniformly random feasible move (the paper's Random baseline)."""

    name = "random"

    def reset(self) -> None:
        pass

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        plan = walled_plan(view)
        if plan is not None:
            options = plan.feasible_moves(view.position)
            if not options:
                return PlanResult((0, 0))
            return PlanResult(options[int(rng.integers(len(options)))])
        moves = feasible_moves(view.position, view.shape)
        if len(moves) == 0:
            return PlanResult((0, 0))
        m = moves[int(rng.integers(len(moves)))]
        return PlanResult((int(m[0]), int(m[1])))


def _lane_columns(width: int, spacing: int) -> list[int]:
    """Lane columns x = s//2, s//2 + s, … (the last one clamped to the border)."""
    if spacing < 1:
        raise ConfigError("lawnmower spacing must be >= 1")
    half = spacing // 2
    xs: list[int] = []
    x = min(half, width - 1)
    while True:
        xs.append(x)
        if x + half >= width - 1:
            break
        x = min(x + spacing, width - 1)
    return xs


def _dedup(points: list[Cell]) -> list[Cell]:
    out = points[:1]
    for p in points[1:]:
        if p != out[-1]:
            out.append(p)
    return out


def lawnmower_waypoints(shape: tuple[int, int], spacing: int) -> list[Cell]:
    """Turning points of a boustrophedon over a (W, H) grid with lanes `spacing` cells apart.

    Lanes run along y at x = s//2, s//2 + s, … (the last one clamped to the border) and
    each lane spans y = s//2 .. H−1−s//2, so a footprint of side s on the lanes covers every
    cell.
    """
    w, h = shape
    xs = _lane_columns(w, spacing)
    half = spacing // 2
    y_lo, y_hi = min(half, h - 1), max(h - 1 - half, 0)
    y_lo = min(y_lo, y_hi)
    points: list[Cell] = []
    for i, lane in enumerate(xs):
        ends = [(lane, y_lo), (lane, y_hi)]
        points.extend(ends if i % 2 == 0 else ends[::-1])
    return _dedup(points)


def map_lane_waypoints(region: NDArray[np.bool_], spacing: int) -> list[Cell]:
    """Turning points of a boustrophedon over the free cells `region` (W, H) of a map.

    The lanes are the open grid's columns (`lawnmower_waypoints`); lane x visits, in
    increasing y on even lanes and decreasing y on odd ones, both ends of each run of free
    cells of column x, each end moved s//2 cells inwards (to the run's middle at most).
    A lane column without free cells has no waypoint.
    """
    w, _ = region.shape
    half = spacing // 2
    points: list[Cell] = []
    for i, lane in enumerate(_lane_columns(w, spacing)):
        col = np.concatenate([[False], region[lane], [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(col))
        ends: list[Cell] = []
        for a, b in zip(edges[::2].tolist(), (edges[1::2] - 1).tolist(), strict=True):
            mid = (a + b) // 2
            lo, hi = min(a + half, mid), max(b - half, mid)
            ends.extend([(lane, lo), (lane, hi)])
        points.extend(ends if i % 2 == 0 else ends[::-1])
    return _dedup(points)


def _imaged(plan: FloorPlan, vis: Visibility, cells: NDArray[np.int64], r_img: int) -> BoolArray:
    """(W, H) cells the camera images (in view, Chebyshev <= r_img) from any of `cells`."""
    seen = np.zeros(plan.shape, dtype=bool)
    near = np.abs(vis.offsets).max(axis=1) <= r_img
    rows = vis.mask[cells[:, 0], cells[:, 1]][:, near]  # (M, F')
    who, f = np.nonzero(rows)
    tgt = cells[who] + vis.offsets[near][f]
    seen[tgt[:, 0], tgt[:, 1]] = True
    return seen


def complete_route(
    plan: FloorPlan, start: Cell, waypoints: list[Cell], vis: Visibility, r_img: int
) -> list[Cell]:
    """`waypoints` with free cells inserted until walking start → waypoints images every
    free cell reachable from `start` (cheapest insertion; module docstring)."""
    region = plan.component_of(start)
    route = [c for c in waypoints if region[c[0], c[1]]]
    legs: dict[tuple[Cell, Cell], list[Cell]] = {}

    def leg(a: Cell, b: Cell) -> list[Cell]:
        if (a, b) not in legs:
            legs[(a, b)] = walk(plan, a, b)
        return legs[(a, b)]

    while True:
        nodes = [start, *route]
        cells = [start]
        for a, b in itertools.pairwise(nodes):
            cells.extend(leg(a, b))
        left = region & ~_imaged(plan, vis, np.asarray(cells, dtype=np.int64), r_img)
        if not left.any():
            return route
        ux, uy = np.argwhere(left)[0]
        u = (int(ux), int(uy))
        d_u = hops_from(plan, u)
        cost = [d_u[a] + d_u[b] - len(leg(a, b)) for a, b in itertools.pairwise(nodes)]
        cost.append(d_u[nodes[-1]])  # or after the last waypoint
        k = int(np.argmin(cost))  # integer move counts: exact, ties to the earliest place
        route.insert(k, u)


def _step_towards(pos: Cell, goal: Cell) -> Cell:
    return (int(np.sign(goal[0] - pos[0])), int(np.sign(goal[1] - pos[1])))


@register_planner("coverage")
class CoveragePlanner:
    """Deterministic lawnmower with lanes spaced by the field of view (2R + 1 by default)."""

    name = "coverage"

    def __init__(self, spacing: int | None = None) -> None:
        self.spacing = spacing
        self.reset()

    def reset(self) -> None:
        self._route: list[Cell] | None = None
        self._index = 0

    def _build(self, view: AgentView) -> None:
        # lanes as wide as the camera's range: objects must be imaged, not only detected
        r = view.sensor.imaging_radius
        spacing = self.spacing if self.spacing is not None else 2 * r + 1
        plan = walled_plan(view)
        if plan is not None:
            self._route = self._map_route(view, plan, spacing)
            self._index = 0
            return
        route = lawnmower_waypoints(view.shape, spacing)
        x, y = view.position

        def dist(c: Cell) -> int:
            return max(abs(c[0] - x), abs(c[1] - y))

        if dist(route[-1]) < dist(route[0]):
            route = route[::-1]
        self._route = route
        self._index = 0

    @staticmethod
    def _map_route(view: AgentView, plan: FloorPlan, spacing: int) -> list[Cell]:
        start = (int(view.position[0]), int(view.position[1]))
        route = map_lane_waypoints(plan.component_of(start), spacing)
        if route:
            hops = hops_from(plan, start)
            if hops[route[-1]] < hops[route[0]]:
                route = route[::-1]
        vis = sensor_visibility(view, plan)
        route = complete_route(plan, start, route, vis, int(view.sensor.imaging_radius))
        return route if route else [start]

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        if self._route is None:
            self._build(view)
        assert self._route is not None
        pos = view.position
        plan = walled_plan(view)
        for _ in range(len(self._route) + 1):
            goal = self._route[self._index]
            move = _step_towards(pos, goal) if plan is None else step_towards(plan, pos, goal)
            if move != (0, 0):
                return PlanResult(move, info={"waypoint_x": goal[0], "waypoint_y": goal[1]})
            self._index += 1
            if self._index == len(self._route):  # finished: sweep back the other way
                self._route = self._route[::-1]
                self._index = 0
        if plan is not None:  # a one-cell region, or a goal out of reach: any feasible move
            options = plan.feasible_moves(pos)
            return PlanResult(options[0] if options else (0, 0))
        moves = feasible_moves(pos, view.shape)  # single-cell route (tiny grid)
        if len(moves) == 0:
            return PlanResult((0, 0))
        return PlanResult((int(moves[0][0]), int(moves[0][1])))
