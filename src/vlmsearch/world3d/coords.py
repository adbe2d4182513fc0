"""Grid cells and headings in MiniWorld's 3D frame: one mapping, used by the scene and the camera.

MiniWorld's world is right-handed with y up; the floor is its x/z plane. A (W, H) plan of
cell size s (metres) covers x in [0, W·s] and z in [0, H·s], and

    cell (x, y) centre  ->  world (X, Z) = ((x + ½)·s, (H − y − ½)·s)

so grid x is world +X and grid y (up on the map, the ROS convention of `world.floorplan`)
is world −Z. The flip keeps the handedness: seen from above (MiniWorld's top view) the 3D
world is the map as drawn, and an object left of the robot on the map is on the left of the
robot's image. (Z = (y + ½)·s would mirror the world: the map's left would be the image's
right.) A heading θ is counter-clockwise on the map from +x (0 faces +x, π/2 faces +y), and
it is MiniWorld's ``dir`` unchanged: MiniWorld faces ``(cos θ, 0, −sin θ)``, which is the
map direction (cos θ, sin θ) under the mapping above.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vlmsearch.world.grid import Cell

__all__ = ["cell_to_world", "cells_to_world", "forward", "world_to_cell"]


def cell_to_world(cell: Cell, shape: tuple[int, int], cell_size: float) -> tuple[float, float]:
    """World (X, Z) in metres of the centre of `cell` on a plan of `shape` = (W, H)."""
    return ((int(cell[0]) + 0.5) * cell_size, (int(shape[1]) - int(cell[1]) - 0.5) * cell_size)


def cells_to_world(
    cells: NDArray[np.int64], shape: tuple[int, int], cell_size: float
) -> NDArray[np.float64]:
    """(N, 2) world (X, Z) of the centres of (N, 2) cells (x, y): `cell_to_world`, vectorized."""
    c = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    return np.stack([(c[:, 0] + 0.5) * cell_size, (shape[1] - c[:, 1] - 0.5) * cell_size], axis=1)


def world_to_cell(xz: tuple[float, float], shape: tuple[int, int], cell_size: float) -> Cell:
    """The cell whose square holds world point (X, Z) (the inverse of `cell_to_world`)."""
    return (math.floor(xz[0] / cell_size), int(shape[1]) - 1 - math.floor(xz[1] / cell_size))


def forward(heading: float) -> NDArray[np.float64]:
    """The unit world vector (X, Y, Z) a camera of `heading` (radians, map CCW from +x) faces."""
    return np.array([math.cos(heading), 0.0, -math.sin(heading)])
