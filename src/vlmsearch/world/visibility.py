"""Line of sight on a floor plan: which cells the sensor and the camera see from each cell.

**The line.** A cell is in view from the robot's cell when it lies in the sensor's square
footprint (Chebyshev radius R), is free, and the straight segment between the two cell
centres crosses no wall: a *supercover* line — every cell whose interior the open segment
passes through must be free. Where the segment passes exactly through a lattice corner it
touches the interiors of neither cell beside it; it is blocked there only when *both* of
those cells are walls (the same rule that forbids a diagonal move between two walls,
`world.floorplan`), so sight never slips through a diagonal gap a robot cannot pass. A
supercover, not Bresenham: Bresenham visits one cell per column and can step over a wall
corner the segment really crosses. `tests/world/test_visibility.py` checks the rule against
dense ray sampling on random maps.

**One table.** `visibility(plan, radius)` precomputes, for every cell and every footprint
offset (in `world.sensor.footprint_offsets` order), whether that offset is in view, and is
cached per map (its digest) and radius. The sensor, the camera, the planners' look counts
and their query opportunities all read this table: one definition of "in view" (DESIGN §9).
On the open grid it is the footprint clipped to the grid, in the same order, so every
open-grid observation is the one of before, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import MapError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_offsets

__all__ = ["Visibility", "line_of_sight", "segment_cells", "visibility"]

#: Largest visibility table (cells × footprint offsets), 256 MB of booleans.
MAX_TABLE = 256 * 2**20


@lru_cache(maxsize=4096)
def segment_cells(dx: int, dy: int) -> tuple[tuple[Cell, ...], tuple[tuple[Cell, Cell], ...]]:
    """The supercover of the segment from cell (0, 0)'s centre to cell (dx, dy)'s centre.

    Returns (cells whose interior the open segment crosses, endpoints excluded; the pairs
    of cells beside each lattice corner the segment passes exactly through). Exact rational
    arithmetic: the segment is x(t) = ½ + dx·t, y(t) = ½ + dy·t for t in (0, 1).
    """
    dx, dy = int(dx), int(dy)
    events: dict[Fraction, list[str]] = {}
    for axis, d in (("x", dx), ("y", dy)):
        if d == 0:
            continue
        # the segment crosses the lattice line k (k integer) at t = (k − ½) / d
        ks = range(1, d + 1) if d > 0 else range(0, d, -1)
        for k in ks:
            events.setdefault(Fraction(2 * k - 1, 2 * d), []).append(axis)
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    x = y = 0
    cells: list[Cell] = []
    corners: list[tuple[Cell, Cell]] = []
    for t in sorted(events):
        axes = events[t]
        if len(axes) == 2:  # through a lattice corner: the two cells beside it
            corners.append(((x + sx, y), (x, y + sy)))
            x, y = x + sx, y + sy
        elif axes[0] == "x":
            x += sx
        else:
            y += sy
        cells.append((x, y))
    if cells and cells[-1] == (dx, dy):
        cells.pop()
    return tuple(cells), tuple(corners)


def line_of_sight(free: NDArray[np.bool_], a: Cell, b: Cell) -> bool:
    """True when both cells are free and the segment between their centres crosses no wall
    (the supercover rule of the module docstring); off the map counts as wall."""
    w, h = free.shape

    def ok(c: Cell) -> bool:
        return 0 <= c[0] < w and 0 <= c[1] < h and bool(free[c[0], c[1]])

    ax, ay = int(a[0]), int(a[1])
    bx, by = int(b[0]), int(b[1])
    if not (ok((ax, ay)) and ok((bx, by))):
        return False
    cells, corners = segment_cells(bx - ax, by - ay)
    if not all(ok((ax + cx, ay + cy)) for cx, cy in cells):
        return False
    return all(ok((ax + p[0], ay + p[1])) or ok((ax + q[0], ay + q[1])) for p, q in corners)


@dataclass(frozen=True, eq=False)
class Visibility:
    """Which footprint offsets are in view from every cell of a plan (see the module doc).

    mask[x, y, f] is True when cell (x, y) + offsets[f] is in view from free cell (x, y):
    on the map, free, and in line of sight. Rows of a wall cell are all False.
    """

    plan: FloorPlan
    radius: int
    offsets: NDArray[np.int64]  # (F, 2), `footprint_offsets(radius)` order
    mask: NDArray[np.bool_]  # (W, H, F)

    def cells(self, position: Cell) -> NDArray[np.int64]:
        """(M, 2) cells in view from `position`, in footprint order (centre included when
        free): on the open grid, `world.sensor.footprint_cells` exactly."""
        x, y = int(position[0]), int(position[1])
        row = self.mask[x, y]
        return self.offsets[row] + np.array([x, y], dtype=np.int64)

    def sees(self, position: Cell, cell: Cell) -> bool:
        """True when `cell` is in view from `position` (within the radius, line of sight)."""
        dx, dy = int(cell[0]) - int(position[0]), int(cell[1]) - int(position[1])
        r = self.radius
        if max(abs(dx), abs(dy)) > r or not self.plan.on_map(position):
            return False
        f = (dx + r) * (2 * r + 1) + (dy + r)  # footprint_offsets is x-major, then y
        return bool(self.mask[int(position[0]), int(position[1]), f])

    def images(self, position: Cell, cell: Cell, image_radius: int) -> bool:
        """True when the camera at `position` can image `cell`: in view and within
        Chebyshev `image_radius` (<= the sensor radius)."""
        dx, dy = int(cell[0]) - int(position[0]), int(cell[1]) - int(position[1])
        return max(abs(dx), abs(dy)) <= image_radius and self.sees(position, cell)


def visibility(plan: FloorPlan, radius: int) -> Visibility:
    """The (cached) visibility table of `plan` for a sensor of Chebyshev radius `radius`."""
    return _visibility(plan, int(radius))


@lru_cache(maxsize=8)
def _visibility(plan: FloorPlan, radius: int) -> Visibility:
    if radius < 0:
        raise MapError(f"sensor radius must be >= 0, got {radius}")
    offsets = footprint_offsets(radius).astype(np.int64)
    w, h = plan.shape
    if w * h * len(offsets) > MAX_TABLE:
        raise MapError(
            f"a {w}x{h} map with sensor radius {radius} needs a visibility table of "
            f"{w * h * len(offsets) / 2**20:.0f} MB (largest {MAX_TABLE // 2**20} MB); "
            "use a smaller map or radius"
        )
    r = radius
    pad = np.zeros((w + 2 * r, h + 2 * r), dtype=bool)
    pad[r : r + w, r : r + h] = plan.free

    def at(c: Cell) -> NDArray[np.bool_]:  # free[x + cx, y + cy] for every (x, y)
        return pad[r + c[0] : r + c[0] + w, r + c[1] : r + c[1] + h]

    mask = np.zeros((w, h, len(offsets)), dtype=bool)
    for f, (dx, dy) in enumerate(offsets):
        ok = plan.free & at((int(dx), int(dy)))
        cells, corners = segment_cells(int(dx), int(dy))
        for c in cells:
            ok &= at(c)
        for p, q in corners:
            ok &= at(p) | at(q)
        mask[:, :, f] = ok
    mask.flags.writeable = False
    return Visibility(plan, radius, offsets, mask)
