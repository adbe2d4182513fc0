"""Panoramas, the numpy projection against what GL rendered, visible share, frustum cells."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.visibility import visibility
from vlmsearch.world3d.camera import (
    CameraConfig,
    View,
    frustum_cells,
    look_at,
    perspective,
    project_points,
    project_volume,
    render_panorama,
    visible_share,
)
from vlmsearch.world3d.coords import cell_to_world
from vlmsearch.world3d.scene import Candidate3D, Scene3D, build_scene
from vlmsearch.world3d.volume import Volume


def test_default_views_tile_the_circle() -> None:
    cam = CameraConfig()
    assert (cam.views, cam.width, cam.height) == (4, 160, 120)
    assert cam.fov_x == 90.0 and cam.fov_y == pytest.approx(73.7398, abs=1e-3)
    # the horizontal fov the vertical one gives at this aspect is exactly 360 / V
    for views, w, h in ((3, 160, 120), (4, 160, 120), (6, 64, 64), (12, 320, 90)):
        c = CameraConfig(views=views, width=w, height=h)
        half_y = math.radians(c.fov_y) / 2
        assert math.degrees(2 * math.atan(math.tan(half_y) * w / h)) == pytest.approx(360 / views)
    heads = CameraConfig(views=4).headings(0.5)
    assert np.allclose(np.diff(heads), math.pi / 2) and heads[0] == 0.5


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"views": 0}, "camera views must be an integer from 1 to 12"),
        ({"views": 13}, "camera views must be an integer from 1 to 12"),
        ({"views": 2}, "cannot cover 360°"),
        ({"views": 1, "fov_deg": 200.0}, "fov_deg"),
        ({"width": 8}, "camera width"),
        ({"height": 4000}, "camera height must be an integer"),
        ({"cam_height": 0.0}, "camera height must be between"),
    ],
)
def test_bad_camera_config_is_a_one_line_config_error(kwargs: dict, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        CameraConfig(**kwargs)
    assert words in str(info.value) and "\n" not in str(info.value)
    assert CameraConfig(views=1, fov_deg=100.0).fov_x == 100.0  # a forward camera is fine


def test_panorama_shapes_and_dtypes(open_scene: Scene3D) -> None:
    pano = render_panorama(open_scene, (5, 5))
    assert pano.rgb.shape == (4, 120, 160, 3) and pano.rgb.dtype == np.uint8
    assert pano.depth.shape == (4, 120, 160) and pano.depth.dtype == np.float32
    # inside a closed 10 m room every pixel is a surface within its diagonal
    assert np.isfinite(pano.depth).all() and pano.depth.min() > 0.04 and pano.depth.max() < 15
    assert len(pano.views) == 4 and pano.cell == (5, 5)
    small = render_panorama(open_scene, (5, 5), CameraConfig(views=6, width=48, height=32))
    assert small.rgb.shape == (6, 32, 48, 3) and small.depth.shape == (6, 32, 48)
    with pytest.raises(ConfigError, match="not a free cell"):
        render_panorama(open_scene, (10, 5))
    with pytest.raises(ConfigError, match="below the wall height 2 m"):
        render_panorama(open_scene, (5, 5), CameraConfig(cam_height=2.5))


def test_numpy_matrices_are_the_ones_gl_used(open_scene: Scene3D) -> None:
    from pyglet.gl import GL_MODELVIEW_MATRIX, GL_PROJECTION_MATRIX, GLfloat, glGetFloatv

    cam = CameraConfig(views=3, width=96, height=80)
    pano = render_panorama(open_scene, (3, 6), cam, heading=0.3)
    last = pano.views[-1]  # GL still holds the matrices of the last render
    gp, gm = (GLfloat * 16)(), (GLfloat * 16)()
    glGetFloatv(GL_PROJECTION_MATRIX, gp)
    glGetFloatv(GL_MODELVIEW_MATRIX, gm)
    assert np.abs(np.array(gp).reshape(4, 4).T - last.projection).max() < 1e-5
    assert np.abs(np.array(gm).reshape(4, 4).T - last.view_matrix).max() < 1e-5


def _red_mask(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r > 90) & (g < 40) & (b < 40)


@pytest.mark.parametrize(("cell", "heading"), [((4, 5), 0.0), ((5, 3), 1.2), ((7, 8), -1.4)])
def test_projection_lands_on_the_rendered_entity(
    open_scene: Scene3D, cell: tuple[int, int], heading: float
) -> None:
    # the red box of `open_scene` stands at (7, 5); each pose has it in view 0
    pano = render_panorama(open_scene, cell, CameraConfig(width=160, height=120), heading)
    view, vol = pano.views[0], open_scene.volumes[0]
    mask = _red_mask(pano.rgb[0])
    assert mask.sum() > 30
    rows, cols = np.nonzero(mask)
    box = project_volume(view, vol)
    assert box is not None
    # a box's silhouette is the hull of its projected corners: same bounding box
    assert abs(box[0] - cols.min()) < 1.5 and abs(box[2] - (cols.max() + 1)) < 1.5
    assert abs(box[1] - rows.min()) < 1.5 and abs(box[3] - (rows.max() + 1)) < 1.5
    # and the pixel centroid is within a few pixels of the projected volume centre
    u, v, z = project_points(view, vol.centre[None])
    assert z[0] > 0 and math.hypot(u[0] - (cols.mean() + 0.5), v[0] - (rows.mean() + 0.5)) < 3
    assert visible_share(view, vol, pano.depth[0]) == 1.0
    assert visible_share(pano.views[2], vol, pano.depth[2]) == 0.0  # behind the camera


def _view(eye: tuple[float, float, float], heading: float) -> View:
    cam = CameraConfig()
    return View(np.array(eye, dtype=float), heading, cam.fov_y, cam.width, cam.height)


def test_project_volume_clips_at_the_near_plane() -> None:
    view = _view((0.0, 0.6, 0.0), 0.0)  # facing +X
    ahead = Volume(
        np.array([3.0, 0.0, 0.0]), 0.0, np.array([-0.2, 0, -0.2]), np.array([0.2, 0.4, 0.2])
    )
    box = project_volume(view, ahead)
    assert box is not None and 0 < box[0] < 80 < box[2] < 160
    behind = Volume(np.array([-3.0, 0.0, 0.0]), 0.0, ahead.lo, ahead.hi)
    assert project_volume(view, behind) is None
    # a long bar from 2 m behind the camera to 3 m ahead, passing under it: its box spans
    # the frame's width and bottom, its top the far end's top edge (0.2 m under the eye at 3 m)
    bar = Volume(
        np.array([0.5, 0.0, 0.0]), 0.0, np.array([-2.5, 0, -0.2]), np.array([2.5, 0.4, 0.2])
    )
    top = 60 + (0.2 / 3.0) / math.tan(math.radians(CameraConfig().fov_y) / 2) * 60
    assert project_volume(view, bar) == pytest.approx((0.0, top, 160.0, 120.0))
    # projecting its corners as they are (some behind the camera) would put them above the
    # horizon, mirrored: the clipping is what gives the box above
    _, v, z = project_points(view, bar.corners())
    assert (z < 0).any() and v[z < 0].min() < 60
    # a point exactly in the camera plane does not divide by zero
    assert np.isfinite(project_points(view, np.array([[0.0, 0.6, 1.0]]))[0]).all()


def test_matrices_match_the_glu_definitions() -> None:
    p = perspective(90.0, 2.0, 1.0, 3.0)
    assert p[0, 0] == pytest.approx(0.5) and p[1, 1] == pytest.approx(1.0)
    assert p[2, 2] == pytest.approx(-2.0) and p[2, 3] == pytest.approx(-3.0) and p[3, 2] == -1
    m = look_at(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 2.0]))  # looking down -Z
    assert np.allclose(m[:3, :3], np.eye(3)) and np.allclose(m[:3, 3], [-1, -2, -3])


def test_visible_share_drops_behind_an_occluder(engine: ModuleType) -> None:
    plan = FloorPlan.open(9, 5)
    target = Candidate3D((6, 2), "ball", "red")
    cam = CameraConfig(width=160, height=120)
    shares = []
    # alone; behind a smaller box one cell in front; behind a wall cell
    for extra, free in (([], None), ([Candidate3D((4, 2), "box", "blue")], None), ([], (4, 2))):
        p = plan
        if free is not None:
            mask = np.ones(plan.shape, dtype=bool)
            mask[free] = False
            p = FloorPlan(mask)
        with build_scene(p, [target, *extra], rng=np.random.default_rng(1)) as scene:
            pano = render_panorama(scene, (2, 2), cam, heading=0.0)
            shares.append(visible_share(pano.views[0], scene.volumes[0], pano.depth[0]))
    alone, partly, walled = shares
    assert alone > 0.95
    assert 0.05 < partly < alone - 0.2
    assert walled == 0.0


def test_frustum_cells_stop_at_walls(engine: ModuleType, walled_plan: FloorPlan) -> None:
    cam = CameraConfig()
    cell = (1, 2)  # left of the wall x = 3, y = 1..3
    x, z = cell_to_world(cell, walled_plan.shape, 1.0)
    views = [View(np.array([x, cam.cam_height, z]), h, cam.fov_y, cam.width, cam.height)
             for h in cam.headings()]  # fmt: skip
    seen = [frustum_cells(walled_plan, cell, v, cell_size=1.0, max_range=4.0) for v in views]
    ahead = {(int(a), int(b)) for a, b in seen[0]}  # facing +x, towards the wall
    # (2, 3) at +45° is view 0's left edge; (2, 1) at -45° its right edge, so view 3's
    assert {(2, 2), (2, 3), (3, 4)} <= ahead and (2, 1) in {(int(a), int(b)) for a, b in seen[3]}
    assert not ahead & {(3, 1), (3, 2), (3, 3), (4, 2), (5, 2), (4, 4)}  # wall, behind it
    # the union of the views is every cell in line of sight within range, each in one view
    allc = [(int(a), int(b)) for part in seen for a, b in part]
    assert len(set(allc)) == len(allc)
    los = visibility(walled_plan, 4)
    want = {(int(a), int(b)) for a, b in los.cells(cell)} - {cell}
    assert set(allc) == {c for c in want if math.dist(c, cell) <= 4.0}
    with pytest.raises(ConfigError):
        frustum_cells(walled_plan, cell, views[0], cell_size=1.0, max_range=0.0)


def test_frustum_cells_agree_with_the_render(engine: ModuleType, walled_plan: FloorPlan) -> None:
    # an object on a cell the view observes shows in it; one behind the wall does not
    cands = [Candidate3D((2, 3), "box", "red"), Candidate3D((5, 2), "box", "red"),
             Candidate3D((5, 4), "barrel", "red")]  # fmt: skip
    with build_scene(walled_plan, cands, rng=np.random.default_rng(2)) as scene:
        pano = render_panorama(scene, (1, 2), heading=0.0)
        view = pano.views[0]
        cells = {(int(a), int(b)) for a, b in frustum_cells(
            walled_plan, (1, 2), view, cell_size=1.0, max_range=6.0)}  # fmt: skip
        for c, vol in zip(cands, scene.volumes, strict=True):
            share = visible_share(view, vol, pano.depth[0])
            assert (share > 0.3) == (c.cell in cells), (c.cell, share)
