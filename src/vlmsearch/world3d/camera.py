"""First-person panoramas from a robot cell, and the camera maths as pure numpy functions.

**Panorama.** V views (`CameraConfig.views`, 1–12) from the cell's centre at
`CameraConfig.cam_height`, view k facing heading θ₀ + k·360°/V; each covers exactly
360°/V horizontally (its vertical fov follows from the frame's aspect,
``fov_y = 2·atan(tan(fov_x / 2)·H / W)``), so the views tile the circle without gap or
overlap. Each view is one MiniWorld render: RGB uint8 and eye-space depth float32 metres.
(1 or 2 views cannot cover 360° with a perspective camera; they take an explicit
`CameraConfig.fov_deg` below 180°.)

**Projection.** MiniWorld sets OpenGL's fixed-function matrices with ``gluPerspective(fov_y,
W/H, 0.04, 100)`` and ``gluLookAt(eye, eye + forward, up = +Y)`` and has no getter for
them; `perspective` and `look_at` rebuild both (tests compare them with the matrices GL
used). A world point maps to pixel ``u = (x_ndc + 1)/2·W`` (right), ``v = (1 − y_ndc)/2·H``
(down; row 0 is the top, as in the frames) and eye depth z (metres along the view axis).

**Visibility.** `visible_share` casts a ray from the eye through sample points of an
object's bounding volume; a sample is visible when its pixel is in the frame and the depth
buffer there (the farthest within one pixel) is no nearer than where the ray *enters* the
volume, less `depth_tolerance`. Comparing with the entry point, not the sample, means the
object's own front never hides its back, while anything in front of the volume does.
(MiniWorld's ``get_visible_ents`` answers only yes or no, from an occlusion query on a
0.2 m box at the object's base, and renders again into the observation buffer.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import visibility
from vlmsearch.world3d.coords import cell_to_world, cells_to_world, forward
from vlmsearch.world3d.scene import Scene3D
from vlmsearch.world3d.volume import Volume

__all__ = [
    "Z_FAR",
    "Z_NEAR",
    "Box2D",
    "CameraConfig",
    "Panorama",
    "View",
    "depth_tolerance",
    "frustum_cells",
    "look_at",
    "perspective",
    "project_points",
    "project_volume",
    "render_panorama",
    "visible_share",
]

#: MiniWorld's near and far planes (hard-coded in ``MiniWorldEnv.render_obs``), metres.
Z_NEAR, Z_FAR = 0.04, 100.0

#: A pixel box (x0, y0, x1, y1): columns [x0, x1), rows [y0, y1), row 0 the top.
Box2D = tuple[float, float, float, float]

VIEWS_RANGE = (1, 12)
FRAME_RANGE = (16, 1280)
CAM_HEIGHT_RANGE = (0.05, 5.0)


@dataclass(frozen=True)
class CameraConfig:
    """The panorama camera.

    views:       number of views around the robot (1–12).
    width, height: frame size in pixels (16–1280 each).
    cam_height:  metres above the floor (0.05–5; the default sees the floor from 0.8 m on).
    fov_deg:     horizontal fov of each view; None: 360/views (needs 3 or more views).
    """

    views: int = 4
    width: int = 160
    height: int = 120
    cam_height: float = 0.6
    fov_deg: float | None = None

    def __post_init__(self) -> None:
        for name, lo, hi in (("views", *VIEWS_RANGE), ("width", *FRAME_RANGE),
                             ("height", *FRAME_RANGE)):  # fmt: skip
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise ConfigError(f"camera {name} must be an integer from {lo} to {hi}, got {v!r}")
        lo_h, hi_h = CAM_HEIGHT_RANGE
        if not (math.isfinite(self.cam_height) and lo_h <= self.cam_height <= hi_h):
            raise ConfigError(
                f"camera height must be between {lo_h:g} and {hi_h:g} m, got {self.cam_height!r}"
            )
        if self.fov_deg is None:
            if self.views < 3:
                raise ConfigError(
                    f"{self.views} view(s) cannot cover 360° with a perspective camera; "
                    "use 3 or more views, or give fov_deg below 180"
                )
        elif not (math.isfinite(self.fov_deg) and 0 < self.fov_deg < 180):
            raise ConfigError(f"camera fov_deg must be in (0, 180), got {self.fov_deg!r}")

    @property
    def fov_x(self) -> float:
        """Horizontal fov of each view, degrees."""
        return 360.0 / self.views if self.fov_deg is None else float(self.fov_deg)

    @property
    def fov_y(self) -> float:
        """Vertical fov of each view, degrees: the one that makes `fov_x` exact at W/H."""
        half = math.radians(self.fov_x) / 2
        return math.degrees(2 * math.atan(math.tan(half) * self.height / self.width))

    def headings(self, heading: float = 0.0) -> NDArray[np.float64]:
        """(V,) view headings in radians, view 0 facing `heading`."""
        return heading + 2 * math.pi * np.arange(self.views) / self.views


def perspective(fov_y: float, aspect: float, near: float = Z_NEAR, far: float = Z_FAR) -> NDArray:
    """(4, 4) row-major matrix of ``gluPerspective(fov_y degrees, aspect, near, far)``."""
    f = 1.0 / math.tan(math.radians(fov_y) / 2)
    return np.array(
        [
            [f / aspect, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, (far + near) / (near - far), 2 * far * near / (near - far)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def look_at(
    eye: NDArray[np.float64],
    target: NDArray[np.float64],
    up: tuple[float, float, float] = (0, 1, 0),
) -> NDArray[np.float64]:
    """(4, 4) row-major world -> eye matrix of ``gluLookAt(eye, target, up)``."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, np.asarray(up, dtype=np.float64))
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass(frozen=True, eq=False)
class View:
    """One camera of a panorama: world `eye` (X, Y, Z), `heading` (radians, map CCW from +x),
    vertical fov `fov_y` (degrees) and the frame size."""

    eye: NDArray[np.float64]
    heading: float
    fov_y: float
    width: int
    height: int

    @cached_property
    def projection(self) -> NDArray[np.float64]:
        return perspective(self.fov_y, self.width / self.height)

    @cached_property
    def view_matrix(self) -> NDArray[np.float64]:
        return look_at(self.eye, self.eye + forward(self.heading))


def project_points(
    view: View, points: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """World points (N, 3) -> pixel u (N,), v (N,) and eye depth z (N,); z > 0 in front.

    u, v are meaningful only where z > 0 (a point behind the camera projects mirrored)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return _project_eye(view, pts @ view.view_matrix[:3, :3].T + view.view_matrix[:3, 3])


def _project_eye(
    view: View, eye: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """`project_points` for points already in eye coordinates."""
    clip = eye @ view.projection[:, :3].T + view.projection[:, 3]
    w = np.where(np.abs(clip[:, 3]) < 1e-12, 1e-12, clip[:, 3])
    u = (clip[:, 0] / w + 1) / 2 * view.width
    v = (1 - clip[:, 1] / w) / 2 * view.height
    return u, v, -eye[:, 2]


# the 12 edges of a box, as pairs of `Volume.corners` indices (corners differing in one bit)
_EDGES = np.array([(i, i | b) for i in range(8) for b in (1, 2, 4) if not i & b])


def project_volume(view: View, volume: Volume, near: float = Z_NEAR) -> Box2D | None:
    """The pixel box of `volume` in `view`, clipped to the frame; None when none of it shows.

    The box is first clipped against the near plane in eye space: its projection is that of
    the corners in front of the plane and of the points where edges cross it, so a volume
    reaching behind the camera still gets the box of its visible part."""
    corners = volume.corners()
    m = view.view_matrix
    eye = corners @ m[:3, :3].T + m[:3, 3]
    z = -eye[:, 2]
    front = z > near
    if not front.any():
        return None
    keep = [eye[front]]
    a, b = _EDGES[:, 0], _EDGES[:, 1]
    cross = front[a] != front[b]
    if cross.any():
        za, zb = z[a[cross]], z[b[cross]]
        t = (za - near) / (za - zb)
        keep.append(eye[a[cross]] + t[:, None] * (eye[b[cross]] - eye[a[cross]]))
    u, v, _ = _project_eye(view, np.concatenate(keep))
    x0, x1 = max(float(u.min()), 0.0), min(float(u.max()), float(view.width))
    y0, y1 = max(float(v.min()), 0.0), min(float(v.max()), float(view.height))
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, y0, x1, y1)


def depth_tolerance(z: NDArray[np.float64], slack: float = 0.05) -> NDArray[np.float64]:
    """How much nearer than expected the depth buffer may read at eye depth `z` (metres):
    `slack` plus two steps of MiniWorld's 16-bit depth buffer there,
    ``z²·(far − near) / (far·near·65535)`` (≈ 1 cm at 5 m, 4 cm at 10 m)."""
    z = np.asarray(z, dtype=np.float64)
    step = z * z * (Z_FAR - Z_NEAR) / (Z_FAR * Z_NEAR * 65535.0)
    return slack + 2.0 * step


def _entry_fraction(volume: Volume, eye: NDArray[np.float64], points: NDArray) -> NDArray:
    """For rays eye -> each point inside `volume`: the fraction t in [0, 1] of the way at
    which the ray enters the volume (slab test in the volume's frame)."""
    o = volume.to_local(eye[None])[0]
    d = (np.asarray(points) - eye) @ volume.rotation  # directions, local frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (volume.lo - o) / d
        t2 = (volume.hi - o) / d
    lo = np.where(d == 0, -np.inf, np.minimum(t1, t2))
    return np.clip(lo.max(axis=1), 0.0, 1.0)


def visible_share(
    view: View, volume: Volume, depth: NDArray[np.float32], samples: int = 5, pixels: int = 1
) -> float:
    """Share of `samples`³ lattice points of `volume` visible in `view` (module doc):
    in the frame, and the (H, W) depth buffer >= the depth at which the ray to them enters
    the volume, less `depth_tolerance`, at one pixel within `pixels` of theirs.

    The neighbourhood is what makes a lone object read 1.0: a face seen at a grazing angle
    (a box top from just above) changes depth by decimetres within a pixel, so the depth at
    a sample's own pixel can read nearer than its exact ray. The price is that an occluder
    hides samples only more than `pixels` inside its outline."""
    pts = volume.grid(int(samples))
    u, v, z = project_points(view, pts)
    inside = (z > Z_NEAR) & (u >= 0) & (u < view.width) & (v >= 0) & (v < view.height)
    if not inside.any():
        return 0.0
    z_entry = _entry_fraction(volume, view.eye, pts[inside]) * z[inside]
    ui, vi = u[inside].astype(np.int64), v[inside].astype(np.int64)
    seen = np.full(len(ui), -np.inf, dtype=np.float64)
    for dv in range(-pixels, pixels + 1):
        rows = np.clip(vi + dv, 0, view.height - 1)
        for du in range(-pixels, pixels + 1):
            seen = np.maximum(seen, depth[rows, np.clip(ui + du, 0, view.width - 1)])
    ok = seen >= z_entry - depth_tolerance(z_entry)
    return float(ok.sum()) / len(pts)


def frustum_cells(
    plan: FloorPlan,
    cell: Cell,
    view: View,
    *,
    cell_size: float,
    max_range: float,
    probe_height: float = 0.0,
) -> NDArray[np.int64]:
    """(M, 2) cells (x, y) that `view` from `cell` observes: free, in line of sight, their
    centre within `max_range` metres (horizontally) of the eye, and the point at
    `probe_height` above that centre inside the view's frame.

    Line of sight is `world.visibility`'s (a supercover ray between cell centres crossing
    no wall cell, no squeezing between two diagonal walls): the one table the 2D sensor and
    the planners read, so the 3D world adds only the frustum and the range."""
    if not (math.isfinite(max_range) and max_range > 0):
        raise ConfigError(f"max_range must be a positive number of metres, got {max_range!r}")
    radius = math.ceil(max_range / cell_size)
    cells = visibility(plan, radius).cells(cell)
    cells = cells[(cells[:, 0] != cell[0]) | (cells[:, 1] != cell[1])]
    xz = cells_to_world(cells, plan.shape, cell_size)
    ex, ez = cell_to_world(cell, plan.shape, cell_size)
    near_enough = np.hypot(xz[:, 0] - ex, xz[:, 1] - ez) <= max_range
    pts = np.column_stack([xz[:, 0], np.full(len(xz), probe_height), xz[:, 1]])
    u, v, z = project_points(view, pts)
    # the views of a panorama meet at u = 0 of one and u = W of the next: a cell exactly on
    # the seam (a diagonal at 45° between 4 views) must fall in one, not in none by rounding
    eps = 1e-9
    in_frame = (z > Z_NEAR) & (u >= -eps) & (u < view.width - eps) & (v >= 0) & (v < view.height)
    return cells[near_enough & in_frame]


@dataclass(frozen=True, eq=False)
class Panorama:
    """V first-person views from one cell: `rgb` (V, H, W, 3) uint8, `depth` (V, H, W)
    float32 eye-space metres, and the `views` (cameras) they were rendered with."""

    cell: Cell
    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    views: tuple[View, ...]


def render_panorama(
    scene: Scene3D, cell: Cell, camera: CameraConfig | None = None, heading: float = 0.0
) -> Panorama:
    """The panorama from the centre of `cell`, view 0 facing `heading` (radians)."""
    camera = camera or CameraConfig()
    if not scene.plan.is_free(cell):
        raise ConfigError(f"the camera cell {tuple(cell)} is not a free cell of the map")
    if camera.cam_height >= scene.config.wall_height:
        # it would see over the walls, which the line of sight of `frustum_cells` says block
        raise ConfigError(
            f"camera height {camera.cam_height:g} m must be below the wall height "
            f"{scene.config.wall_height:g} m"
        )
    x, z = cell_to_world(cell, scene.plan.shape, scene.config.cell_size)
    eye = np.array([x, camera.cam_height, z])
    rgbs, depths, views = [], [], []
    for h in camera.headings(heading):
        rgb, depth = scene.render(
            (x, z),
            float(h),
            cam_height=camera.cam_height,
            fov_y=camera.fov_y,
            width=camera.width,
            height=camera.height,
        )
        rgbs.append(rgb)
        depths.append(depth)
        views.append(View(eye, float(h), camera.fov_y, camera.width, camera.height))
    return Panorama((int(cell[0]), int(cell[1])), np.stack(rgbs), np.stack(depths), tuple(views))
