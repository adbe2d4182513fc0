"""The MiniWorld side of the 3D world: the environment subclass and the entities we draw.

Importing this module starts the engine headless (`world3d.headless.load_miniworld`), so it
raises `Engine3DError` where the ``3d`` extra or a system library is missing; `world3d.scene`
imports it only when a scene is built. Everything here is OpenGL drawing or MiniWorld
bookkeeping; the geometry the rest of vlmsearch reasons with is in `world3d.volume`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlmsearch.world3d.headless import load_miniworld

_mw = load_miniworld()  # headless before the imports below load pyglet.gl

import pyglet  # noqa: E402
from miniworld.entity import COLORS, Box, Entity  # noqa: E402
from miniworld.miniworld import TEX_DENSITY, MiniWorldEnv  # noqa: E402
from miniworld.objmesh import ObjMesh  # noqa: E402
from miniworld.opengl import FrameBuffer, Texture  # noqa: E402
from miniworld.params import DEFAULT_PARAMS  # noqa: E402
from pyglet import gl  # noqa: E402

__all__ = ["COLORS", "EntitySpec", "SceneEnv", "WallSpec", "mesh_bounds"]

#: MiniWorld's near and far planes, hard-coded in ``MiniWorldEnv.render_obs``.
Z_NEAR, Z_FAR = 0.04, 100.0

_MESH_DIR = os.path.join(os.path.dirname(os.path.abspath(str(_mw.__file__))), "meshes")


class _UntexturedMesh(ObjMesh):  # type: ignore[misc]
    """A shipped mesh read without its textures: we draw meshes flat in one colour, and
    decoding a mesh's texture (pyglet converts it pixel by pixel) costs up to a second."""

    def _load_mtl(self, model_file: str) -> dict[str, dict[str, Any]]:
        materials: dict[str, dict[str, Any]] = super()._load_mtl(model_file)
        return {k: {n: v for n, v in m.items() if n != "map_Kd"} for k, m in materials.items()}


_MESHES: dict[str, Any] = {}


def _mesh(name: str) -> Any:
    if name not in _MESHES:
        # an absolute path: MiniWorld's lookup would first try `name` relative to the working
        # directory (utils.get_file_path), so a file called "cone" there would be read instead
        _MESHES[name] = _UntexturedMesh(os.path.join(_MESH_DIR, f"{name}.obj"))
    return _MESHES[name]


def mesh_bounds(name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(min, max) corners of a shipped mesh in its own units (base at y = 0, centred in x/z)."""
    m = _mesh(name)
    return np.asarray(m.min_coords, dtype=np.float64), np.asarray(m.max_coords, dtype=np.float64)


@dataclass(frozen=True)
class EntitySpec:
    """One candidate as the engine draws it: a Box (mesh None) or a shipped mesh, flat in
    `rgb`, `height` metres tall, standing at world (x, z) turned by `yaw` radians."""

    mesh: str | None
    rgb: tuple[float, float, float]
    height: float
    x: float
    z: float
    yaw: float
    width: float = 0.0  # a Box's side (x and z); unused for meshes


@dataclass(frozen=True)
class WallSpec:
    """An axis-aligned block of wall, floor to `height`, over world [x0, x1] × [z0, z1]."""

    x0: float
    x1: float
    z0: float
    z1: float
    height: float


class TintedMesh(Entity):  # type: ignore[misc]
    """A shipped mesh drawn in one flat colour (textures off), static.

    MiniWorld's `MeshEnt` draws a mesh with its texture and material colours, so only the
    ball and key meshes come in the six colours; this copies a mesh's triangles with every
    vertex in `rgb`, so every kind can be shown in every colour the same way. The scale is
    baked into the copied vertices: `MeshEnt`'s ``glScalef`` also scales the normals (GL
    does not renormalize them), which washes a scaled-down mesh out towards white.
    """

    def __init__(self, mesh_name: str, rgb: Sequence[float], height: float) -> None:
        super().__init__()
        mesh = _mesh(mesh_name)
        sx, sy, sz = (float(v) for v in mesh.max_coords)
        self.scale = height / sy
        self.radius = math.sqrt(sx * sx + sz * sz) * self.scale
        self.height = height
        self.vlists = []
        for vl in mesh.vlists:
            n = len(vl.vertices) // 3
            colours = np.tile(np.asarray(rgb, dtype=np.float32), n)
            verts = np.asarray(vl.vertices[:], dtype=np.float32) * np.float32(self.scale)
            self.vlists.append(
                pyglet.graphics.vertex_list(
                    n, ("v3f", verts), ("n3f", vl.normals[:]), ("c3f", colours)
                )
            )

    @property
    def is_static(self) -> bool:
        return True

    def render(self) -> None:
        gl.glPushMatrix()
        gl.glTranslatef(*self.pos)
        gl.glRotatef(self.dir * 180 / math.pi, 0, 1, 0)
        gl.glDisable(gl.GL_TEXTURE_2D)
        for vl in self.vlists:
            vl.draw(gl.GL_TRIANGLES)
        gl.glPopMatrix()


class WallBlock(Entity):  # type: ignore[misc]
    """A static axis-aligned block drawn with the room's wall texture: MiniWorld's walls are
    room outlines only, so the walls inside a plan are drawn as these blocks."""

    def __init__(self, wall: WallSpec, texture: Any) -> None:
        super().__init__()
        self.wall = wall
        self.texture = texture
        self.radius = 0.0
        self.height = wall.height

    @property
    def is_static(self) -> bool:
        return True

    def render(self) -> None:
        w, t = self.wall, self.texture
        su, sv = TEX_DENSITY / t.width, TEX_DENSITY / t.height
        x0, x1, z0, z1, y1 = w.x0, w.x1, w.z0, w.z1, w.height
        # (normal, four corners counter-clockwise seen from outside, texture axes)
        faces = (
            ((0, 0, 1), ((x1, y1, z1), (x0, y1, z1), (x0, 0, z1), (x1, 0, z1)), (0, 1)),
            ((0, 0, -1), ((x0, y1, z0), (x1, y1, z0), (x1, 0, z0), (x0, 0, z0)), (0, 1)),
            ((-1, 0, 0), ((x0, y1, z1), (x0, y1, z0), (x0, 0, z0), (x0, 0, z1)), (2, 1)),
            ((1, 0, 0), ((x1, y1, z0), (x1, y1, z1), (x1, 0, z1), (x1, 0, z0)), (2, 1)),
            ((0, 1, 0), ((x1, y1, z1), (x1, y1, z0), (x0, y1, z0), (x0, y1, z1)), (0, 2)),
        )
        gl.glColor3f(1, 1, 1)
        gl.glEnable(gl.GL_TEXTURE_2D)
        t.bind()
        gl.glBegin(gl.GL_QUADS)
        for normal, corners, (a, b) in faces:
            gl.glNormal3f(*normal)
            for p in corners:
                gl.glTexCoord2f(p[a] * su, p[b] * sv)
                gl.glVertex3f(*p)
        gl.glEnd()


class SceneEnv(MiniWorldEnv):  # type: ignore[misc]
    """One rectangular room with wall blocks and candidates, all placed explicitly.

    No randomness: the parameters are MiniWorld's defaults with every range collapsed
    (``DEFAULT_PARAMS.no_random()``), domain randomisation is off, and every entity gets
    an explicit position and yaw (MiniWorld draws a random one only when it is missing).
    """

    def __init__(
        self,
        *,
        size: tuple[float, float],
        wall_height: float,
        textures: tuple[str, str, str],
        ceiling: bool,
        walls: Sequence[WallSpec],
        entities: Sequence[EntitySpec],
    ) -> None:
        # MiniWorldEnv.__init__ calls reset(), which calls _gen_world: store the layout first
        self._size = size
        self._wall_height = wall_height
        self._textures = textures
        self._ceiling = ceiling
        self._walls = tuple(walls)
        self._entity_specs = tuple(entities)
        self.candidates: list[Any] = []
        super().__init__(
            obs_width=32,
            obs_height=24,
            window_width=32,  # the human-view buffer is never shown: keep it small
            window_height=24,
            params=DEFAULT_PARAMS.no_random(),
            domain_rand=False,
        )
        self._buffers: dict[tuple[int, int], Any] = {}

    def _gen_world(self) -> None:
        floor, wall, ceil = self._textures
        self.add_rect_room(
            min_x=0.0,
            max_x=self._size[0],
            min_z=0.0,
            max_z=self._size[1],
            wall_height=self._wall_height,
            floor_tex=floor,
            wall_tex=wall,
            ceil_tex=ceil,
            no_ceiling=not self._ceiling,
        )
        wall_tex = Texture.get(wall)  # the room's wall texture (rng None: the first version)
        for w in self._walls:
            self.place_entity(WallBlock(w, wall_tex), pos=np.array([0.0, 0.0, 0.0]), dir=0.0)
        self.candidates = []
        for e in self._entity_specs:
            if e.mesh is None:
                ent = Box(color="red", size=[e.width, e.height, e.width])
            else:
                ent = TintedMesh(e.mesh, e.rgb, e.height)
            self.place_entity(ent, pos=np.array([e.x, 0.0, e.z]), dir=e.yaw)
            self.candidates.append(ent)
        self.place_agent(pos=np.array([0.5, 0.0, 0.5]), dir=0.0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        out = super().reset(seed=seed, options=options)
        for e, ent in zip(self._entity_specs, self.candidates, strict=True):
            if e.mesh is None:  # Box.randomize looked up its colour by name; set the rgb
                ent.color_vec = np.asarray(e.rgb, dtype=np.float64)
        return out

    def buffer(self, width: int, height: int) -> Any:
        """The frame buffer of this size (made once, in this world's GL context)."""
        key = (int(width), int(height))
        if key not in self._buffers:
            self.shadow_window.switch_to()
            # 4 samples: llvmpipe's maximum (MiniWorld's 8 falls back with a printed note)
            self._buffers[key] = FrameBuffer(key[0], key[1], 4)
        return self._buffers[key]

    def first_person(
        self,
        position: tuple[float, float],
        heading: float,
        cam_height: float,
        fov_y: float,
        width: int,
        height: int,
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB (H, W, 3) uint8 and eye-space depth (H, W) float32 metres, one render."""
        a = self.agent
        a.pos = np.array([position[0], 0.0, position[1]])
        a.dir = float(heading)
        a.cam_height = float(cam_height)
        a.cam_fov_y = float(fov_y)
        fb = self.buffer(width, height)
        rgb = self.render_obs(fb)
        depth = fb.get_depth_map(Z_NEAR, Z_FAR)[:, :, 0]
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth, dtype=np.float32)

    def close(self) -> None:
        super().close()
        self.shadow_window.close()
