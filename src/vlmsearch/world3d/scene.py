"""A MiniWorld scene built from a floor plan: walls extruded from wall cells, candidates as objects.

**Layout.** MiniWorld has walls only as room outlines, so the scene is one rectangular room
over the plan's bounding box (its outline is the map's edge, which `world.floorplan` already
treats as wall) and one static block per *maximal rectangle* of wall cells
(`wall_rectangles`, a greedy merge of row runs, so a map's walls are a few blocks, not one
per cell). A block stands from the floor to `SceneConfig.wall_height` and is drawn with
the room's wall texture. The open grid is the bare room.

**Coordinates.** One cell is `SceneConfig.cell_size` metres. Cell (x, y)'s centre is world
``((x + ½)·s, (H − y − ½)·s)`` on MiniWorld's x/z floor and a heading is MiniWorld's
``dir`` (map CCW from +x): `world3d.coords` says why y is flipped.

**Candidates.** Each stands on its cell's centre, a (kind, colour) from `KINDS` × `COLOURS`,
drawn flat in that colour (a box, or a shipped mesh with its texture off), sized as a
fraction of the cell, turned by a yaw drawn from the explicit `np.random.Generator` —
the only randomness; MiniWorld's own domain randomisation is off (`world3d._engine.SceneEnv`).
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError, ScenarioError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell, as_cell
from vlmsearch.world3d.coords import cell_to_world
from vlmsearch.world3d.headless import engine_error
from vlmsearch.world3d.volume import Volume

__all__ = [
    "COLOURS",
    "KINDS",
    "TEXTURES",
    "Candidate3D",
    "Kind",
    "Scene3D",
    "SceneConfig",
    "build_scene",
    "wall_rectangles",
]

#: The colours MiniWorld names (``miniworld.entity.COLORS``), shown on every kind.
COLOURS = ("blue", "green", "grey", "purple", "red", "yellow")


@dataclass(frozen=True)
class Kind:
    """How a kind of object is drawn: a box (mesh None) or a shipped mesh, `height` a
    fraction of the cell size (a box is a cube of that side)."""

    mesh: str | None
    height: float


#: The kinds the 3D world shows; each fits inside its cell (width <= 0.5 cell).
KINDS: dict[str, Kind] = {
    "box": Kind(None, 0.4),
    "ball": Kind("ball", 0.45),
    "key": Kind("key", 0.2),
    "barrel": Kind("barrel", 0.6),
    "cone": Kind("cone", 0.55),
    "duckie": Kind("duckie", 0.4),
    "potion": Kind("potion", 0.5),
}

#: MiniWorld's shipped textures (``miniworld/textures/NAME_1.png``).
TEXTURES = (
    "airduct_grate",
    "asphalt",
    "brick_wall",
    "cardboard",
    "ceiling_tile_noborder",
    "ceiling_tiles",
    "cinder_blocks",
    "concrete",
    "concrete_tiles",
    "drywall",
    "floor_tiles_bw",
    "grass",
    "lava",
    "marble",
    "metal_grill",
    "picket_fence",
    "rock",
    "slime",
    "stucco",
    "water",
    "white",
    "wood",
    "wood_planks",
)

CELL_SIZE_RANGE = (0.25, 5.0)
WALL_HEIGHT_RANGE = (0.5, 10.0)
OBJECT_SCALE_RANGE = (0.25, 1.0)


def _in_range(name: str, value: float, bounds: tuple[float, float], unit: str = "") -> None:
    lo, hi = bounds
    if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{name} must be between {lo:g} and {hi:g}{unit}, got {value!r}")


@dataclass(frozen=True)
class SceneConfig:
    """How a plan becomes a 3D scene.

    cell_size:     metres per grid cell (0.25–5), independent of the plan's own resolution.
    wall_height:   metres (0.5–10), the room's and every wall block's.
    object_scale:  multiplies every kind's height (0.25–1; 1 keeps objects within their cell).
    floor_texture, wall_texture, ceiling_texture: names of `TEXTURES`.
    ceiling:       False leaves the room open to MiniWorld's sky colour.
    """

    cell_size: float = 1.0
    wall_height: float = 2.0
    object_scale: float = 1.0
    floor_texture: str = "wood"
    wall_texture: str = "stucco"
    ceiling_texture: str = "white"
    ceiling: bool = True

    def __post_init__(self) -> None:
        _in_range("cell_size", self.cell_size, CELL_SIZE_RANGE, " m")
        _in_range("wall_height", self.wall_height, WALL_HEIGHT_RANGE, " m")
        _in_range("object_scale", self.object_scale, OBJECT_SCALE_RANGE)
        for name in ("floor_texture", "wall_texture", "ceiling_texture"):
            tex = getattr(self, name)
            if tex not in TEXTURES:
                raise ConfigError(
                    f"unknown {name.replace('_', ' ')} {tex!r}; MiniWorld ships: "
                    + ", ".join(TEXTURES)
                )


@dataclass(frozen=True)
class Candidate3D:
    """A candidate object of the 3D world: its cell, kind (`KINDS`) and colour (`COLOURS`)."""

    cell: Cell
    kind: str
    colour: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "cell", as_cell(self.cell))
        if self.kind not in KINDS:
            raise ConfigError(
                f"the 3D world cannot show kind {self.kind!r}; it shows: " + ", ".join(KINDS)
            )
        if self.colour not in COLOURS:
            raise ConfigError(
                f"the 3D world cannot show colour {self.colour!r}; it shows: " + ", ".join(COLOURS)
            )


def wall_rectangles(free: NDArray[np.bool_]) -> list[tuple[int, int, int, int]]:
    """Wall cells of a (W, H) free mask as disjoint rectangles (x0, x1, y0, y1), half-open.

    Greedy row-run merge: each column x splits into maximal runs of wall cells along y; a
    run extends the rectangle of the same run in column x − 1, else starts one. The result
    covers exactly the wall cells; sorted by (x0, y0).
    """
    wall = ~np.asarray(free, dtype=bool)
    w = wall.shape[0]
    rects: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}  # run (y0, y1) -> first column
    for x in range(w + 1):
        runs: set[tuple[int, int]] = set()
        if x < w:
            col = np.concatenate([[False], wall[x], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(col))
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)}
        for run in [r for r in open_ if r not in runs]:
            rects.append((open_.pop(run), x, run[0], run[1]))
        for run in runs:
            open_.setdefault(run, x)
    return sorted(rects, key=lambda r: (r[0], r[2]))


# Only one scene's static display list is in MiniWorld's GL objects at a time: every
# MiniWorldEnv compiles its walls and static entities into display list 1, shared by all
# contexts of the process. The scene that renders after another recompiles its own.
_static_owner: list[int] = [0]


@dataclass(eq=False)
class Scene3D:
    """A built scene: the plan, its candidates, their bounding volumes (index-aligned with
    `candidates`) and the engine that renders it. Close it (or use ``with``) to free the GL
    context."""

    plan: FloorPlan
    config: SceneConfig
    candidates: tuple[Candidate3D, ...]
    volumes: tuple[Volume, ...]
    walls: tuple[tuple[int, int, int, int], ...]
    _world: Any = field(repr=False)

    @property
    def size(self) -> tuple[float, float]:
        """The room's extent (X, Z) in metres."""
        s = self.config.cell_size
        return (self.plan.shape[0] * s, self.plan.shape[1] * s)

    def render(
        self,
        position: tuple[float, float],
        heading: float,
        *,
        cam_height: float,
        fov_y: float,
        width: int,
        height: int,
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """One first-person view from world (X, Z) `position`: RGB (H, W, 3) uint8 and the
        eye-space depth (H, W) float32 in metres (MiniWorld's far plane, 100 m, where
        nothing is drawn), from one render."""
        if self._world is None:
            raise ConfigError("this 3D scene is closed")
        if _static_owner[0] != id(self):
            self._world.shadow_window.switch_to()
            self._world._render_static()
            _static_owner[0] = id(self)
        return self._world.first_person(position, heading, cam_height, fov_y, width, height)

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None
            if _static_owner[0] == id(self):
                _static_owner[0] = 0

    def __enter__(self) -> Scene3D:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _engine_module() -> Any:
    try:
        from vlmsearch.world3d import _engine
    except Exception as exc:  # the engine's failures come as several exception types
        err = engine_error(exc)
        if err is None:
            raise
        raise err from exc
    return _engine


def _volume(engine: Any, kind: Kind, scale: float, x: float, z: float, yaw: float) -> Volume:
    h = kind.height * scale
    if kind.mesh is None:
        lo, hi = np.array([-h / 2, 0.0, -h / 2]), np.array([h / 2, h, h / 2])
    else:
        mlo, mhi = engine.mesh_bounds(kind.mesh)
        k = h / float(mhi[1])  # the mesh is scaled to its height (MeshEnt's rule)
        lo, hi = mlo * k, mhi * k
    return Volume(np.array([x, 0.0, z]), float(yaw), lo, hi)


def build_scene(
    plan: FloorPlan,
    candidates: Sequence[Candidate3D],
    config: SceneConfig | None = None,
    *,
    rng: np.random.Generator,
) -> Scene3D:
    """Build the 3D scene of `plan` with `candidates` on their cells (see the module doc).

    `rng` draws each candidate's yaw, uniform in [−π, π), in candidate order. Raises
    `ScenarioError` for a candidate off the map, on a wall or sharing a cell, and
    `Engine3DError` when the engine cannot start.
    """
    config = config or SceneConfig()
    cands = tuple(candidates)
    seen: set[Cell] = set()
    for c in cands:
        if not plan.is_free(c.cell):
            raise ScenarioError(f"candidate cell {c.cell} is not a free cell of the map")
        if c.cell in seen:
            raise ScenarioError(f"two candidates share cell {c.cell}")
        seen.add(c.cell)
    yaws = rng.uniform(-math.pi, math.pi, size=len(cands))
    engine = _engine_module()
    s, (w, h) = config.cell_size, plan.shape
    rects = wall_rectangles(plan.free)
    walls = [
        engine.WallSpec(x0 * s, x1 * s, (h - y1) * s, (h - y0) * s, config.wall_height)
        for x0, x1, y0, y1 in rects
    ]
    specs, volumes = [], []
    for c, yaw in zip(cands, yaws, strict=True):
        kind = KINDS[c.kind]
        x, z = cell_to_world(c.cell, plan.shape, s)
        height = kind.height * config.object_scale * s
        rgb = tuple(float(v) for v in engine.COLORS[c.colour])
        specs.append(engine.EntitySpec(kind.mesh, rgb, height, x, z, float(yaw), width=height))
        volumes.append(_volume(engine, kind, config.object_scale * s, x, z, float(yaw)))
    try:
        # MiniWorld prints a note when the GL driver has fewer multisamples than it asks
        # for (llvmpipe: 4 of 8); it would end up in every CLI run's output
        with contextlib.redirect_stdout(io.StringIO()):
            world = engine.SceneEnv(
                size=(w * s, h * s),
                wall_height=config.wall_height,
                textures=(config.floor_texture, config.wall_texture, config.ceiling_texture),
                ceiling=config.ceiling,
                walls=walls,
                entities=specs,
            )
    except Exception as exc:  # a missing font library fails here, at pyglet's text label
        err = engine_error(exc)
        if err is None:
            raise
        raise err from exc
    scene = Scene3D(plan, config, cands, tuple(volumes), tuple(rects), world)
    _static_owner[0] = id(scene)  # the new world compiled its own display list
    return scene
