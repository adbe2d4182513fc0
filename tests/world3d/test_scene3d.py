"""Scenes from floor plans: wall blocks, candidates, validation, determinism (really rendered)."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.errors import ConfigError, ScenarioError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import parse_text_map
from vlmsearch.world3d.camera import CameraConfig, render_panorama
from vlmsearch.world3d.coords import cell_to_world, world_to_cell
from vlmsearch.world3d.scene import (
    COLOURS,
    KINDS,
    Candidate3D,
    Scene3D,
    SceneConfig,
    build_scene,
    wall_rectangles,
)


def _cover(rects: list[tuple[int, int, int, int]], shape: tuple[int, int]) -> np.ndarray:
    count = np.zeros(shape, dtype=np.int64)
    for x0, x1, y0, y1 in rects:
        assert x0 < x1 and y0 < y1
        count[x0:x1, y0:y1] += 1
    return count


@pytest.mark.parametrize("seed", range(20))
def test_wall_rectangles_cover_exactly_the_wall_cells(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 12)), int(rng.integers(1, 12)))
    free = rng.random(shape) < rng.uniform(0.2, 0.9)
    count = _cover(wall_rectangles(free), shape)
    assert np.array_equal(count, (~free).astype(np.int64))  # each wall cell once, no free one


def test_wall_rectangles_merge_runs_into_few_blocks() -> None:
    # a room's outline walls and one interior wall: 4 sides + 1 segment
    plan = parse_text_map(
        "##########\n#........#\n#...#....#\n#...#....#\n#........#\n##########\n"
    )
    rects = wall_rectangles(plan.free)
    assert len(rects) == 5
    assert (4, 5, 2, 4) in rects  # the interior segment x = 4, y = 2..3 in one block
    assert wall_rectangles(np.ones((6, 4), dtype=bool)) == []
    assert wall_rectangles(np.zeros((6, 4), dtype=bool)) == [(0, 6, 0, 4)]


def test_cell_world_mapping_round_trips_and_keeps_handedness() -> None:
    shape, s = (7, 5), 0.5
    for x in range(7):
        for y in range(5):
            X, Z = cell_to_world((x, y), shape, s)
            assert world_to_cell((X, Z), shape, s) == (x, y)
    # map +y (up) is world -Z, so the map's CCW heading is MiniWorld's dir unchanged
    (x0, z0), (x1, z1) = cell_to_world((2, 2), shape, s), cell_to_world((2, 3), shape, s)
    assert x1 == x0 and z1 == pytest.approx(z0 - s)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"cell_size": 0.1}, "cell_size must be between 0.25 and 5 m"),
        ({"cell_size": 6.0}, "cell_size must be between 0.25 and 5 m"),
        ({"cell_size": float("nan")}, "cell_size"),
        ({"wall_height": 0.1}, "wall_height"),
        ({"object_scale": 3.0}, "object_scale"),
        ({"wall_texture": "tartan"}, "MiniWorld ships: airduct_grate"),
    ],
)
def test_bad_scene_config_is_a_one_line_config_error(kwargs: dict, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        SceneConfig(**kwargs)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_unknown_kind_or_colour_names_what_the_engine_shows() -> None:
    with pytest.raises(ConfigError) as info:
        Candidate3D((0, 0), "teapot", "red")
    msg = str(info.value)
    assert "'teapot'" in msg and all(k in msg for k in KINDS) and "\n" not in msg
    with pytest.raises(ConfigError) as info:
        Candidate3D((0, 0), "ball", "orange")
    msg = str(info.value)
    assert "'orange'" in msg and all(c in msg for c in COLOURS) and "\n" not in msg


def test_candidates_must_stand_on_distinct_free_cells(walled_plan: FloorPlan) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ScenarioError, match="not a free cell"):
        build_scene(walled_plan, [Candidate3D((3, 2), "box", "red")], rng=rng)
    with pytest.raises(ScenarioError, match="not a free cell"):
        build_scene(walled_plan, [Candidate3D((9, 0), "box", "red")], rng=rng)
    two = [Candidate3D((1, 1), "box", "red"), Candidate3D((1, 1), "ball", "blue")]
    with pytest.raises(ScenarioError, match="share cell"):
        build_scene(walled_plan, two, rng=rng)


def test_every_kind_fits_its_cell_in_every_colour(engine: ModuleType) -> None:
    plan = FloorPlan.open(len(KINDS), len(COLOURS))
    cands = [
        Candidate3D((i, j), kind, colour)
        for i, kind in enumerate(KINDS)
        for j, colour in enumerate(COLOURS)
    ]
    with build_scene(plan, cands, rng=np.random.default_rng(0)) as scene:
        assert len(scene.volumes) == len(cands)
        for c, vol in zip(cands, scene.volumes, strict=True):
            corners = vol.corners()
            cx, cz = cell_to_world(c.cell, plan.shape, 1.0)
            assert (
                np.abs(corners[:, 0] - cx).max() <= 0.5 and np.abs(corners[:, 2] - cz).max() <= 0.5
            )
            assert corners[:, 1].min() == pytest.approx(0.0) and 0.1 < corners[:, 1].max() < 1.0


def test_open_grid_scene_is_one_room(open_scene: Scene3D) -> None:
    assert open_scene.walls == ()
    assert open_scene.size == (10.0, 10.0)
    world = open_scene._world
    assert len(world.rooms) == 1
    assert (world.min_x, world.max_x, world.min_z, world.max_z) == (0.0, 10.0, 0.0, 10.0)


def test_text_map_walls_stand_where_the_map_has_them(
    engine: ModuleType, walled_plan: FloorPlan
) -> None:
    cfg = SceneConfig(cell_size=0.5)
    with build_scene(walled_plan, [], cfg, rng=np.random.default_rng(0)) as scene:
        assert scene.walls == ((3, 4, 1, 4),)
        cam = CameraConfig(views=4, width=80, height=60)
        # from (0, 2) facing +x: the wall block's face x = 3 cells, 2.5 cells ahead
        pano = render_panorama(scene, (0, 2), cam, heading=0.0)
        assert pano.depth[0, 30, 40] == pytest.approx(2.5 * 0.5, abs=0.02)
        # facing -x: the room's own wall at x = 0, half a cell behind
        assert pano.depth[2, 30, 40] == pytest.approx(0.5 * 0.5, abs=0.02)
        # from (0, 0) facing +x the row y = 0 is open to the room's wall at x = 7
        row0 = render_panorama(scene, (0, 0), cam, heading=0.0)
        assert row0.depth[0, 30, 40] == pytest.approx(6.5 * 0.5, abs=0.03)


def test_same_seed_same_scene_and_images(engine: ModuleType) -> None:
    plan = FloorPlan.open(6, 6)
    cands = [Candidate3D((4, 3), "duckie", "yellow"), Candidate3D((1, 4), "cone", "blue")]
    images = []
    yaws = []
    for seed in (3, 3, 4):
        with build_scene(plan, cands, rng=np.random.default_rng(seed)) as scene:
            world = scene._world
            assert world.domain_rand is False
            # MiniWorld's parameters all collapsed to their defaults: nothing to sample
            assert all(np.all(p.min == p.max) for p in world.params.params.values())
            images.append(render_panorama(scene, (2, 2), CameraConfig(width=64, height=48)).rgb)
            yaws.append([v.yaw for v in scene.volumes])
    assert np.array_equal(images[0], images[1]) and yaws[0] == yaws[1]
    assert yaws[0] != yaws[2] and all(-math.pi <= y < math.pi for y in yaws[2])


def test_two_live_scenes_each_render_their_own_walls(
    engine: ModuleType, walled_plan: FloorPlan
) -> None:
    # every MiniWorld env compiles its static geometry into the same GL display list
    cam = CameraConfig(width=64, height=48)
    with build_scene(walled_plan, [], rng=np.random.default_rng(0)) as walled:
        before = render_panorama(walled, (1, 2), cam).depth
        with build_scene(FloorPlan.open(7, 5), [], rng=np.random.default_rng(0)) as bare:
            open_depth = render_panorama(bare, (1, 2), cam).depth
            again = render_panorama(walled, (1, 2), cam).depth
            assert np.array_equal(before, again)
            assert not np.array_equal(before, open_depth)
            assert np.array_equal(render_panorama(bare, (1, 2), cam).depth, open_depth)
    with pytest.raises(ConfigError, match="closed"):
        render_panorama(walled, (1, 2), cam)


_FRESH = """
import hashlib, numpy as np
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world3d.camera import CameraConfig, render_panorama
from vlmsearch.world3d.scene import Candidate3D, build_scene
cands = [Candidate3D((4, 3), "duckie", "yellow"), Candidate3D((1, 4), "cone", "blue")]
with build_scene(FloorPlan.open(6, 6), cands, rng=np.random.default_rng(3)) as scene:
    rgb = render_panorama(scene, (2, 2), CameraConfig(width=64, height=48)).rgb
print("HASH", hashlib.sha256(rgb.tobytes()).hexdigest())
"""


def test_a_fresh_process_renders_the_same_images(engine: ModuleType) -> None:
    # same seed, same images across processes; and here, after other scenes were built and
    # closed, the textures cached in GL still draw the same
    import hashlib
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _FRESH], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    fresh = next(ln.split()[1] for ln in done.stdout.splitlines() if ln.startswith("HASH"))
    plan = FloorPlan.open(6, 6)
    cands = [Candidate3D((4, 3), "duckie", "yellow"), Candidate3D((1, 4), "cone", "blue")]
    with build_scene(plan, cands, rng=np.random.default_rng(3)) as scene:
        rgb = render_panorama(scene, (2, 2), CameraConfig(width=64, height=48)).rgb
    assert hashlib.sha256(rgb.tobytes()).hexdigest() == fresh
