"""Occupancy sensor: footprint, detections with p_d / p_fa (paper §III-A, eq. 3-5).

The footprint is the square of Chebyshev radius R around the robot, clipped to
the grid ((2R+1)^2 cells in the interior; the paper preset uses R = 1, a 3x3
view); on a floor plan only its free cells in line of sight (`world.visibility`), so a
false alarm behind a wall cannot happen. Each occupied cell in view is detected with
probability p_d, each empty one raises a false alarm with probability p_fa,
independently. The sensor returns observations only: which cells were seen and which
fired, plus the cells where a *real* object was detected (the camera can crop an image there;
a false alarm perturbs the occupancy belief but yields no object view).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vlmsearch.config import SensorConfig

__all__ = [
    "footprint_offsets",
]


def footprint_offsets(radius: int) -> np.ndarray:
    """(M, 2) integer offsets of the Chebyshev-radius footprint, row-major, centre included
    (read-only, one array per radius: planners ask for it per candidate and step)."""
    return _offsets(int(radius))


@lru_cache(maxsize=16)
def _offsets(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    dx, dy = np.meshgrid(r, r, indexing="ij")
    out = np.stack([dx.ravel(), dy.ravel()], axis=1)
    out.flags.writeable = False
    return out


def footprint_cells(pos: tuple[int, int], shape: tuple[int, int], radius: int) -> np.ndarray:
    """(M, 2) cells (x, y) in view from `pos`, clipped to a grid of `shape` = (W, H)."""
    cells = footprint_offsets(radius) + np.asarray(pos, dtype=np.int64)
    inside = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < shape[1])
    )
    return cells[inside]


@dataclass(frozen=True)
class OccupancyObservation:
    """What the occupancy sensor reports at one step (no ground truth)."""

    position: tuple[int, int]
    cells: np.ndarray  # (M, 2) cells in view
    detected: np.ndarray  # (M,) bool: sensor fired at that cell
    object_cells: tuple[tuple[int, int], ...]  # detected cells holding a real, viewable object


def sense(
    occupancy: np.ndarray,
    pos: tuple[int, int],
    sensor: SensorConfig,
    rng: np.random.Generator,
    cells: np.ndarray | None = None,
) -> OccupancyObservation:
    """Simulate one occupancy measurement from `pos` on the true (W, H) occupancy map.

    `cells`: the (M, 2) cells in view (a floor plan's line of sight, `world.visibility`);
    None: the footprint clipped to the grid (the open grid's view, the same cells)."""
    if cells is None:
        cells = footprint_cells(pos, occupancy.shape, sensor.radius)
    occ = occupancy[cells[:, 0], cells[:, 1]]
    u = rng.random(len(cells))
    detected = np.where(occ, u < sensor.p_detect, u < sensor.p_false_alarm)
    hits = cells[detected & occ]
    return OccupancyObservation(
        position=(int(pos[0]), int(pos[1])),
        cells=cells,
        detected=detected,
        object_cells=tuple((int(x), int(y)) for x, y in hits),
    )
