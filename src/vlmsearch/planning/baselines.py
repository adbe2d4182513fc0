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
visibility table, within R_img — and the unseen run above it in its column are inserted as
a pair of waypoints where they lengthen the route least (cheapest insertion in numbers of
moves), until no cell is left. Every inserted cell is a new waypoint the robot stands on,
so this ends. The route is cached per map, start and sensor (`map_coverage_route`).
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.navigation import hops_from, step_towards, walk, walled_plan
from vlmsearch.planning.paths import feasible_moves
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility, visibility

__all__: list[str] = []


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


def _imaged(vis: Visibility, cells: NDArray[np.int64], r_img: int) -> NDArray[np.int64]:
    """Flat indices (x·H + y, sorted, unique) of the cells the camera images (in view,
    Chebyshev <= r_img) from any of `cells` (M, 2)."""
    near = np.abs(vis.offsets).max(axis=1) <= r_img
    rows = vis.mask[cells[:, 0], cells[:, 1]][:, near]  # (M, F')
    who, f = np.nonzero(rows)
    tgt = cells[who] + vis.offsets[near][f]
    return np.unique(tgt[:, 0] * vis.plan.shape[1] + tgt[:, 1])


def complete_route(
    plan: FloorPlan, start: Cell, waypoints: list[Cell], vis: Visibility, r_img: int
) -> list[Cell]:
    """`waypoints` with free cells inserted until walking start → waypoints (`walk`) images
    every free cell reachable from `start`.

    While a cell is left unimaged, the first one u (x-major) and the run of unimaged cells
    above it in its column, u..q, are inserted as a pair (walked straight along the column)
    where they lengthen the route least — cheapest insertion in numbers of moves over every
    place and both directions, ties to the earliest place, then u first. A place is between
    two waypoints joined by a path (or after the last one), never inside a lane: a leg
    along one free run of a column (a lane run, an inserted pair) is kept whole, so an
    insertion does not undo what the lanes image. Every inserted cell is a new waypoint,
    and waypoints are stood on, so this ends.
    """
    w, h = plan.shape
    region = plan.component_of(start).ravel()
    route = [(int(c[0]), int(c[1])) for c in waypoints if region[c[0] * h + c[1]]]
    looks: dict[tuple[Cell, Cell], NDArray[np.int64]] = {}

    def leg(a: Cell, b: Cell) -> NDArray[np.int64]:  # what walking a -> b images
        got = looks.get((a, b))
        if got is None:
            cells = np.asarray([a, *walk(plan, a, b)], dtype=np.int64)
            got = looks[(a, b)] = _imaged(vis, cells, r_img)
        return got

    count = np.zeros(w * h, dtype=np.int64)
    nodes = [(int(start[0]), int(start[1])), *route]
    count[leg(nodes[0], nodes[0])] += 1
    for a, b in itertools.pairwise(nodes):
        count[leg(a, b)] += 1
    lengths = [int(hops_from(plan, b)[a]) for a, b in itertools.pairwise(nodes)]
    free_col = region.reshape(w, h)

    def along_run(a: Cell, b: Cell) -> bool:  # a, b on one free run of a column
        lo, hi = sorted((a[1], b[1]))
        return a[0] == b[0] and bool(free_col[a[0], lo : hi + 1].all())

    whole = [along_run(a, b) for a, b in itertools.pairwise(nodes)]
    while True:
        left = region & (count == 0)
        if not left.any():
            return nodes[1:]
        k0 = int(np.argmax(left))
        ux, uy = divmod(k0, h)
        uy_end = uy
        while uy_end + 1 < h and left[ux * h + uy_end + 1]:
            uy_end += 1
        p, q = (ux, uy), (ux, uy_end)
        d_p, d_q = hops_from(plan, p), hops_from(plan, q)
        seg = int(d_p[q])
        flat = np.asarray([c[0] * h + c[1] for c in nodes], dtype=np.int64)
        dp, dq = d_p.ravel()[flat], d_q.ravel()[flat]
        ln = np.where(whole, np.inf, np.asarray(lengths, dtype=np.float64))
        # place i: between nodes i and i+1 (a final place after the last node), forward
        # (p then q) or backward; integer move counts, so the argmin is exact
        fwd = np.append(dp[:-1] + dq[1:] - ln, dp[-1]) + seg
        bwd = np.append(dq[:-1] + dp[1:] - ln, dq[-1]) + seg
        both = np.stack([fwd, bwd], axis=1).ravel()  # (place, direction), place-major
        i, back = divmod(int(np.argmin(both)), 2)
        first, second = (q, p) if back else (p, q)
        new = [first] if first == second else [first, second]
        a = nodes[i]
        chain = [a, *new] + ([nodes[i + 1]] if i + 1 < len(nodes) else [])
        if i + 1 < len(nodes):
            count[leg(a, nodes[i + 1])] -= 1
            del lengths[i], whole[i]
        for j, (c, d) in enumerate(itertools.pairwise(chain)):
            count[leg(c, d)] += 1
            lengths.insert(i + j, int(hops_from(plan, d)[c]))
            whole.insert(i + j, (c, d) == (first, second) and first != second)
        nodes[i + 1 : i + 1] = new


@lru_cache(maxsize=32)
def map_coverage_route(
    plan: FloorPlan, start: Cell, spacing: int, radius: int, image_radius: int
) -> tuple[Cell, ...]:
    """Coverage's first sweep on a map from `start` (module docstring), cached per map,
    start and sensor: the lane waypoints (`map_lane_waypoints`) over the start's free
    region, begun from the end nearer the start (in moves), completed (`complete_route`)."""
    route = map_lane_waypoints(plan.component_of(start), spacing)
    if route:
        hops = hops_from(plan, start)
        if hops[route[-1]] < hops[route[0]]:
            route = route[::-1]
    route = complete_route(plan, start, route, visibility(plan, radius), image_radius)
    return tuple(route) if route else (start,)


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
        sensor = view.sensor
        r, ri = int(sensor.radius), int(sensor.imaging_radius)
        return list(map_coverage_route(plan, start, int(spacing), r, ri))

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
