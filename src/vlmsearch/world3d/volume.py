"""The bounding volume of an object in the 3D world: an oriented box, and points on it.

MiniWorld draws an entity translated to its floor point ``pos`` and turned by ``glRotatef(yaw,
0, 1, 0)``; its volume is the box [lo, hi] of its local frame (base at y = 0) under that
rotation: local (x, y, z) -> pos + (c·x + s·z, y, −s·x + c·z) with c, s = cos, sin yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["Volume"]


@dataclass(frozen=True, eq=False)
class Volume:
    """An oriented bounding box: floor point `pos` (world X, Y, Z), `yaw` (radians, about +Y)
    and the local corners `lo`, `hi` (metres, base at y = 0)."""

    pos: NDArray[np.float64]
    yaw: float
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    @cached_property
    def rotation(self) -> NDArray[np.float64]:
        """(3, 3) local -> world rotation (``glRotatef(yaw, 0, 1, 0)``)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    @property
    def centre(self) -> NDArray[np.float64]:
        """The world centre of the box."""
        return self.rotation @ ((self.lo + self.hi) / 2) + self.pos

    def to_world(self, local: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) local points -> (N, 3) world points."""
        return np.asarray(local, dtype=np.float64) @ self.rotation.T + self.pos

    def to_local(self, world: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) world points (or directions, with ``pos`` already taken off) -> local."""
        return (np.asarray(world, dtype=np.float64) - self.pos) @ self.rotation

    def corners(self) -> NDArray[np.float64]:
        """(8, 3) world corners, index bits (x, y, z) = (i >> 2 & 1, i >> 1 & 1, i & 1)."""
        return self.grid(2)

    def grid(self, n: int) -> NDArray[np.float64]:
        """(n³, 3) world points of an n × n × n lattice spanning the box (corners included),
        x-major then y then z."""
        return self.to_world(self.lo + _unit_grid(int(n)) * (self.hi - self.lo))


@lru_cache(maxsize=16)
def _unit_grid(n: int) -> NDArray[np.float64]:
    axis = np.linspace(0.0, 1.0, n)
    out = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    out.flags.writeable = False
    return out
