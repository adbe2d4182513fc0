"""Baseline planners of the paper's study (§V-B): Random and deterministic Coverage.

`random` picks a uniformly random feasible 8-connected move each step. `coverage` sweeps a
boustrophedon (lawnmower) whose lanes are spaced by the field-of-view width 2R + 1, so the
sweep sees every cell once; it starts from the pattern end nearest the start cell, walks
there greedily, and after finishing sweeps back the other way, forever.
"""

from __future__ import annotations

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.paths import feasible_moves
from vlmsearch.world.grid import Cell

__all__: list[str] = []


@register_planner("random")
class RandomPlanner:
    """Uniformly random feasible move (the paper's Random baseline)."""

    name = "random"

    def reset(self) -> None:
        pass

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        moves = feasible_moves(view.position, view.shape)
        if len(moves) == 0:
            return PlanResult((0, 0))
        m = moves[int(rng.integers(len(moves)))]
        return PlanResult((int(m[0]), int(m[1])))


def lawnmower_waypoints(shape: tuple[int, int], spacing: int) -> list[Cell]:
    """Turning points of a boustrophedon over a (W, H) grid with lanes `spacing` cells apart.

    Lanes run along y at x = s//2, s//2 + s, … (the last one clamped to the border) and
    each lane spans y = s//2 .. H−1−s//2, so a footprint of side s on the lanes covers every
    cell.
    """
    w, h = shape
    if spacing < 1:
        raise ConfigError("lawnmower spacing must be >= 1")
    half = spacing // 2
    xs: list[int] = []
    x = min(half, w - 1)
    while True:
        xs.append(x)
        if x + half >= w - 1:
            break
        x = min(x + spacing, w - 1)
    y_lo, y_hi = min(half, h - 1), max(h - 1 - half, 0)
    y_lo = min(y_lo, y_hi)
    points: list[Cell] = []
    for i, lane in enumerate(xs):
        ends = [(lane, y_lo), (lane, y_hi)]
        points.extend(ends if i % 2 == 0 else ends[::-1])
    dedup = [points[0]]
    for p in points[1:]:
        if p != dedup[-1]:
            dedup.append(p)
    return dedup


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
        route = lawnmower_waypoints(view.shape, spacing)
        x, y = view.position

        def dist(c: Cell) -> int:
            return max(abs(c[0] - x), abs(c[1] - y))

        if dist(route[-1]) < dist(route[0]):
            route = route[::-1]
        self._route = route
        self._index = 0

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        if self._route is None:
            self._build(view)
        assert self._route is not None
        pos = view.position
        for _ in range(len(self._route) + 1):
            goal = self._route[self._index]
            move = _step_towards(pos, goal)
            if move != (0, 0):
                return PlanResult(move, info={"waypoint_x": goal[0], "waypoint_y": goal[1]})
            self._index += 1
            if self._index == len(self._route):  # finished: sweep back the other way
                self._route = self._route[::-1]
                self._index = 0
        moves = feasible_moves(pos, view.shape)  # single-cell route (tiny grid)
        if len(moves) == 0:
            return PlanResult((0, 0))
        return PlanResult((int(moves[0][0]), int(moves[0][1])))
