"""Floor plans: which cells of the lattice are free, the cell size, and how a robot moves.

A `FloorPlan` is part of the world *and known to the agent* (the standard assumption of
object search, DESIGN §9): a (W, H) boolean array of free cells indexed ``[x, y]``, the
resolution in metres per cell and the ROS origin, so positions can be reported in metres.
The open grid of the paper is the plan with every cell free (`FloorPlan.open`).

**Coordinates.** Cell (x, y) has x along the first array axis (columns of a map image,
left to right) and y along the second (image rows *from the bottom*), the ROS ``map_server``
convention: the image's top row is y = H − 1. A text map's first line is likewise its top
row. The metric position of cell (x, y) is ``origin + resolution · (x + ½, y + ½)``
(rotated by the origin's yaw, as ROS does).

**Motion** (eq. 2 on a map): a move of `MOVES` is feasible when it stays on the map, ends on
a free cell and, for a diagonal move, does not cut a corner *between two walls* (both
orthogonal neighbours it passes are walls). The same squeeze rule closes line of sight
through a diagonal gap (`world.visibility`), so a robot can see every cell it can step to.

Loading maps — ``builtin:NAME``, ROS YAML, images, text maps — is `world.maps`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from vlmsearch.errors import MapError
from vlmsearch.world.actions import MOVES
from vlmsearch.world.grid import Cell

__all__ = ["FloorPlan", "open_plan"]

_MOVES = np.array(MOVES, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """Free cells of a (W, H) lattice, indexed ``[x, y]``, with the map's metric frame.

    free:        (W, H) bool, True where a robot may stand and an object may lie.
    resolution:  metres per cell (ROS ``resolution``; 1.0 when the map has none).
    origin:      (x, y, yaw) of cell (0, 0)'s lower-left corner in metres and radians.
    name:        what the plan was loaded from (``builtin:office``, a path, ``open``).
    """

    free: NDArray[np.bool_]
    resolution: float = 1.0
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "open"

    def __post_init__(self) -> None:
        free = np.array(self.free, dtype=bool)
        if free.ndim != 2 or free.shape[0] < 1 or free.shape[1] < 1:
            raise MapError(f"a floor plan is a non-empty 2-D array, got shape {free.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise MapError(f"map resolution must be a positive number, got {self.resolution!r}")
        if len(self.origin) != 3 or not all(math.isfinite(float(v)) for v in self.origin):
            raise MapError(f"map origin must be three finite numbers, got {self.origin!r}")
        free.flags.writeable = False
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "origin", tuple(float(v) for v in self.origin))
        object.__setattr__(self, "resolution", float(self.resolution))

    @classmethod
    def open(cls, width: int, height: int) -> FloorPlan:
        """The paper's open grid: every cell free."""
        return cls(np.ones((int(width), int(height)), dtype=bool), name="open")

    # -- what the map is ------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    @property
    def n_free(self) -> int:
        return int(self.free.sum())

    @property
    def is_open(self) -> bool:
        """Every cell free: the paper's open grid (no wall anywhere)."""
        return bool(self.free.all())

    @cached_property
    def digest(self) -> str:
        """sha256 of shape, free cells and resolution: the identity caches and traces use."""
        h = hashlib.sha256()
        h.update(f"{self.shape[0]}x{self.shape[1]}@{self.resolution!r}:".encode())
        h.update(np.packbits(self.free, axis=None).tobytes())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FloorPlan):
            return NotImplemented
        return self.digest == other.digest and self.origin == other.origin

    def __hash__(self) -> int:
        return hash(self.digest)

    def on_map(self, cell: Cell) -> bool:
        return 0 <= int(cell[0]) < self.shape[0] and 0 <= int(cell[1]) < self.shape[1]

    def is_free(self, cell: Cell) -> bool:
        """True for a free cell on the map (off the map counts as wall)."""
        return self.on_map(cell) and bool(self.free[int(cell[0]), int(cell[1])])

    def free_cells(self) -> NDArray[np.int64]:
        """(n_free, 2) free cells (x, y) in x-major order (the order candidates are drawn in)."""
        return np.argwhere(self.free).astype(np.int64)

    def to_metres(self, cell: Cell) -> tuple[float, float]:
        """The metric position of the centre of `cell` in the map frame (ROS convention)."""
        u = (int(cell[0]) + 0.5) * self.resolution
        v = (int(cell[1]) + 0.5) * self.resolution
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        return (ox + c * u - s * v, oy + s * u + c * v)

    # -- motion ---------------------------------------------------------------------------------

    @cached_property
    def move_table(self) -> NDArray[np.bool_]:
        """(W, H, 8) feasibility of each move of `MOVES` from each cell (read-only).

        A move is feasible when it starts and ends on free cells of the map and, if diagonal,
        not both orthogonal cells it passes between are walls (no squeezing between walls).
        Moves from a wall cell are all infeasible.
        """
        w, h = self.shape
        pad = np.zeros((w + 2, h + 2), dtype=bool)
        pad[1:-1, 1:-1] = self.free
        out = np.zeros((w, h, len(MOVES)), dtype=bool)
        for m, (dx, dy) in enumerate(MOVES):
            ok = self.free & pad[1 + dx : w + 1 + dx, 1 + dy : h + 1 + dy]
            if dx and dy:
                ok &= pad[1 + dx : w + 1 + dx, 1 : h + 1] | pad[1 : w + 1, 1 + dy : h + 1 + dy]
            out[:, :, m] = ok
        out.flags.writeable = False
        return out

    def feasible_moves(self, cell: Cell) -> tuple[Cell, ...]:
        """The moves of `MOVES` a robot at `cell` may make, in that order."""
        x, y = int(cell[0]), int(cell[1])
        if not self.on_map((x, y)):
            return ()
        row = self.move_table[x, y]
        return tuple(MOVES[m] for m in range(len(MOVES)) if row[m])

    def can_move(self, cell: Cell, move: Cell) -> bool:
        dx, dy = int(move[0]), int(move[1])
        if (dx, dy) not in MOVES or not self.on_map(cell):
            return False
        return bool(self.move_table[int(cell[0]), int(cell[1]), MOVES.index((dx, dy))])

    @cached_property
    def move_graph(self) -> csr_matrix:
        """The free-cell motion graph as a sparse (W·H, W·H) matrix, node ``x·H + y``, edge
        weight the step length (1 orthogonal, √2 diagonal): for `scipy.sparse.csgraph`."""
        w, h = self.shape
        src, dst, wt = [], [], []
        idx = np.arange(w * h).reshape(w, h)
        for m, (dx, dy) in enumerate(MOVES):
            xs, ys = np.nonzero(self.move_table[:, :, m])
            src.append(idx[xs, ys])
            dst.append(idx[xs + dx, ys + dy])
            wt.append(np.full(len(xs), math.sqrt(2.0) if dx and dy else 1.0))
        return csr_matrix(
            (np.concatenate(wt), (np.concatenate(src), np.concatenate(dst))), shape=(w * h, w * h)
        )

    def component_of(self, cell: Cell) -> NDArray[np.bool_]:
        """(W, H) mask of the free cells reachable from free `cell` by feasible moves."""
        if not self.is_free(cell):
            raise MapError(f"cell {tuple(int(c) for c in cell)} is not a free cell of the map")
        _, labels = connected_components(self.move_graph, directed=False)
        grid = labels.reshape(self.shape)
        return self.free & (grid == grid[int(cell[0]), int(cell[1])])

    def reachable_from(self, cell: Cell) -> FloorPlan:
        """This plan with the free cells the robot cannot reach from `cell` turned to walls.

        The world lives on the start's free region: a sealed room (or a speck of free space
        outside a ROS map's walls) holds no candidate and is never searched.
        """
        keep = self.component_of(cell)
        if keep.sum() == self.n_free:
            return self
        return FloorPlan(keep, self.resolution, self.origin, self.name)

    def nearest_free(self, cell: Cell) -> Cell:
        """The free cell nearest to `cell` (Chebyshev, then Euclidean, then x-major)."""
        cells = self.free_cells()
        if len(cells) == 0:
            raise MapError(f"map {self.name!r} has no free cell")
        d = cells - np.asarray([int(cell[0]), int(cell[1])])
        key = np.lexsort((cells[:, 1], cells[:, 0], (d**2).sum(axis=1), np.abs(d).max(axis=1)))
        x, y = cells[key[0]]
        return (int(x), int(y))


@lru_cache(maxsize=64)
def open_plan(shape: tuple[int, int]) -> FloorPlan:
    """The (cached) open grid of `shape` = (W, H): `FloorPlan.open`."""
    return FloorPlan.open(int(shape[0]), int(shape[1]))
