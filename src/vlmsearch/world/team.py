"""Teams of robots in the world: start cells and simultaneous moves without collisions.

K robots share one `World` (one scenario, one camera, one sensor stream that the robots
read in turn, robot 0 first). Each team step every robot makes one move of eq. 2 at once;
no two robots may stand in one cell (`resolve_moves`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.layout import Layout, world_layout

__all__ = ["default_starts", "resolve_moves", "team_starts"]


def default_starts(
    shape: tuple[int, int], centre: Cell, k: int, plan: FloorPlan | None = None
) -> tuple[Cell, ...]:
    """K start cells spread around `centre`: robot 0 at the centre (the single robot's start),
    robots 1..K-1 evenly around a ring of radius max(1, min(W, H) // 6); a ring cell off the
    grid, taken, or (on a floor plan `plan`) not a free cell of it moves to the nearest
    free cell (Chebyshev, then row-major)."""
    w, h = shape
    n_free = w * h if plan is None else plan.n_free
    if not 1 <= k <= n_free:
        raise ConfigError(f"team.robots={k}: a {w}x{h} grid holds 1..{n_free} robots")

    def usable(c: Cell) -> bool:
        return c not in taken and (plan is None or plan.is_free(c))

    radius = max(1, min(w, h) // 6)
    out: list[Cell] = [centre]
    taken = {centre}
    for i in range(1, k):
        theta = 2.0 * math.pi * (i - 1) / (k - 1)
        want = (
            min(w - 1, max(0, centre[0] + round(radius * math.cos(theta)))),
            min(h - 1, max(0, centre[1] + round(radius * math.sin(theta)))),
        )
        if not usable(want):
            free = [(x, y) for x in range(w) for y in range(h) if usable((x, y))]
            want = min(free, key=lambda c: (max(abs(c[0] - want[0]), abs(c[1] - want[1])), c))
        out.append(want)
        taken.add(want)
    return tuple(out)


def team_starts(preset: Preset, layout: Layout | None = None) -> tuple[Cell, ...]:
    """The team's start cells: ``team.starts``, or `default_starts` around the start cell
    on the world's floor plan (`layout`: the world's, default `world_layout(preset)`)."""
    team = preset.team
    if team.starts is not None:
        return tuple((int(x), int(y)) for x, y in team.starts)
    lay = layout if layout is not None else world_layout(preset)
    plan = None if preset.world.map is None else lay.plan
    return default_starts(lay.plan.shape, lay.start, team.robots, plan)


def resolve_moves(
    positions: Sequence[Cell], targets: Sequence[Cell]
) -> tuple[tuple[Cell, ...], tuple[bool, ...]]:
    """Simultaneous moves: (new cells, blocked flags). A robot whose target cell another
    robot ends in (or also wants) stays where it is; repeated until no two share a cell.
    Robots may swap cells (they pass each other between cells)."""
    if len(positions) != len(targets):
        raise ConfigError("one target cell per robot")
    new = list(targets)
    blocked = [False] * len(new)
    while True:
        count: dict[Cell, int] = {}
        for c in new:
            count[c] = count.get(c, 0) + 1
        clash = [i for i, c in enumerate(new) if count[c] > 1 and new[i] != positions[i]]
        if not clash:
            break
        for i in clash:
            new[i] = positions[i]
            blocked[i] = True
    return tuple(new), tuple(blocked)
