"""The world's layout: which floor plan, where the robots start, and whether the task fits.

`world_layout(preset)` resolves ``world.map`` (None: the paper's open grid of width x
height) and the start cell, and checks the task against the map before anything runs
(every mistake one `MapError` line; studies and `vlmsearch episode` build a world before
they write a file, so a bad map fails first):

- the start (``world.start``, default: the free cell nearest the map's centre) must be a
  free cell with at least one feasible move (a boxed-in robot is refused, never silent);
- the world lives on the start's free region: free cells the robot cannot reach from it
  (a sealed room, a speck of free space outside a ROS map's walls) count as walls, so no
  candidate is ever placed where the robot could not go (`FloorPlan.reachable_from`);
  `vlmsearch map show` reports how many cells that drops;
- the region must hold the candidates and the robots on distinct cells (N + K free cells)
  and at least one sensor footprint ((2R + 1)² cells);
- team starts (``team.starts``) must be free cells of the start's region.

On the open grid none of these checks is added (the paper's world, bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from vlmsearch.config import MAX_GRID_SIDE, Preset
from vlmsearch.errors import ConfigError, MapError
from vlmsearch.world.floorplan import FloorPlan, open_plan
from vlmsearch.world.grid import Cell
from vlmsearch.world.maps import default_start, load_map

__all__ = ["Layout", "world_layout"]


@dataclass(frozen=True)
class Layout:
    """The resolved floor plan (the start's region) and the robot's start cell."""

    plan: FloorPlan
    start: Cell
    #: Free cells of the loaded map outside the start's region (counted as walls).
    dropped: int = 0


def world_layout(preset: Preset) -> Layout:
    """The floor plan and start of `preset`'s world, checked (see the module docstring)."""
    w = preset.world
    if w.map is None:
        return Layout(open_plan(w.shape), w.start_cell)
    n_hi = w.n_candidates if w.n_candidates_range is None else w.n_candidates_range[1]
    spec = w.map.strip()
    return _checked(
        load_map(spec),
        spec,
        w.start,
        n_hi,
        preset.team.robots,
        preset.team.starts,
        preset.sensor.radius,
        preset,
    )


@lru_cache(maxsize=32)
def _region(loaded: FloorPlan, start: Cell) -> FloorPlan:
    return loaded.reachable_from(start)


def _checked(
    loaded: FloorPlan,
    spec: str,
    start: Cell | None,
    n_candidates: int,
    robots: int,
    starts: tuple[Cell, ...] | None,
    radius: int,
    preset: Preset,
) -> Layout:
    w, h = loaded.shape
    if w > MAX_GRID_SIDE or h > MAX_GRID_SIDE:
        raise MapError(
            f"map {spec!r} is {w}x{h} cells; the world holds at most {MAX_GRID_SIDE} per side"
        )
    if loaded.n_free == 0:
        raise MapError(f"map {spec!r} has no free cell")
    if start is None:
        cell = default_start(loaded)
    else:
        cell = (int(start[0]), int(start[1]))
        if not loaded.on_map(cell):
            raise MapError(f"world.start {cell} lies outside the {w}x{h} map {spec!r}")
        if not loaded.is_free(cell):
            raise MapError(f"world.start {cell} is a wall of map {spec!r}; start on a free cell")
    if not loaded.feasible_moves(cell):
        raise MapError(
            f"the start {cell} on map {spec!r} has no free neighbour: the robot cannot move"
        )
    plan = _region(loaded, cell)
    footprint = (2 * radius + 1) ** 2
    if plan.n_free < footprint:
        raise MapError(
            f"the start's free region of map {spec!r} has {plan.n_free} cells, fewer than one "
            f"sensor footprint ({footprint} cells at sensor.radius={radius})"
        )
    need = n_candidates + robots
    if plan.n_free < need:
        raise MapError(
            f"the start's free region of map {spec!r} has {plan.n_free} cells; "
            f"{n_candidates} candidates and {robots} robot(s) need {need}"
        )
    for s in starts or ():
        c = (int(s[0]), int(s[1]))
        if not loaded.on_map(c):
            raise MapError(f"team.starts: cell {c} lies outside the {w}x{h} map {spec!r}")
        if not loaded.is_free(c):
            raise MapError(f"team.starts: cell {c} is a wall of map {spec!r}")
        if not plan.is_free(c):
            raise MapError(f"team.starts: cell {c} cannot be reached from the start {cell}")
    try:
        preset.check_cells(plan.n_free)
    except ConfigError as exc:
        raise MapError(f"map {spec!r}: {exc}") from None
    return Layout(plan, cell, loaded.n_free - plan.n_free)
