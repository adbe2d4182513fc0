"""`world.engine=miniworld`: the 3D World behind the grid's API, its episodes, replays, the
Gymnasium environment and the CLI's one-line errors (issue 29)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from vlmsearch.config import PRESETS, Preset, apply_overrides, get_preset
from vlmsearch.config3d import Engine3DConfig
from vlmsearch.errors import ConfigError, Engine3DError
from vlmsearch.world.simulator import World, make_world
from vlmsearch.world.visibility import visibility
from vlmsearch.world3d import scene as scene_module
from vlmsearch.world3d.camera import View, project_points
from vlmsearch.world3d.crops import crop
from vlmsearch.world3d.world import World3D, unproject

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
#: Colour only (every object a box): what today's embedded VLM reads from crops.
COLOUR_VOCAB = str(FIXTURES / "vocab_3d_color.toml")

#: A 15x9 map with a wall x = 6, y = 1..7 (first line the top row, y = 8).
WALL_MAP = """\
...............
......#........
......#........
......#........
......#........
......#........
......#........
......#........
...............
"""


def _preset(*sets: str, base: str = "quick") -> Preset:
    return apply_overrides(
        get_preset(base), ["world.engine=miniworld", "world.vocabulary=3d", *sets]
    )


@pytest.fixture(scope="module")
def world(engine: ModuleType) -> Any:
    w = make_world(_preset("world.width=8", "world.height=8", "world.n_candidates=6"), 3)
    yield w
    w.close()


CELLS = [(1, 1), (4, 4), (6, 2), (2, 6)]


def _sense_all(w: World3D) -> list[Any]:
    out = []
    for cell in CELLS:
        obs = w.sense(cell)
        out.append((obs.cells.copy(), obs.detected.copy(), obs.object_cells, w.frame))
    return out


def test_make_world_picks_the_engine(world: World3D) -> None:
    assert isinstance(world, World3D)
    assert type(make_world(get_preset("quick"), 3)) is World  # the grid stays the grid
    assert len(world.scene.candidates) == len(world.scenario.candidates)
    for c3, c in zip(world.scene.candidates, world.scenario.candidates, strict=True):
        a = c.attribute_dict()
        assert (c3.cell, c3.kind, c3.colour) == (c.cell, a["kind"], a["color"])


def test_sense_and_camera_are_deterministic_per_seed(engine: ModuleType) -> None:
    p = _preset("world.width=8", "world.height=8", "world.n_candidates=6")
    runs = []
    for _ in range(2):
        w = make_world(p, 3)
        assert isinstance(w, World3D)
        runs.append((_sense_all(w), w))
    (a, wa), (b, wb) = runs
    for (ca, da, oa, fa), (cb, db, ob, fb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ca, cb)
        np.testing.assert_array_equal(da, db)
        assert oa == ob
        np.testing.assert_array_equal(fa.panorama.rgb, fb.panorama.rgb)
        assert [d.box for d in fa.detections] == [d.box for d in fb.detections]
    seen = [i for i, obs in enumerate(a) if obs[2]]
    assert seen, "no object detected from four cells of an 8x8 world with 6 objects"
    last = len(CELLS) - 1
    if seen[-1] != last:  # the camera crops the last panorama: sense there again, in both
        for w in (wa, wb):
            w.sense(CELLS[seen[-1]])
    cell = a[seen[-1]][2][0]
    ia, ba, sa, na = wa.camera(cell)
    ib, bb, sb, nb = wb.camera(cell)
    np.testing.assert_array_equal(ia, ib)
    assert (ba, sa, na) == (bb, sb, nb) == (0.0, sa, 0)
    assert wa.view(cell, 0)[0] is ia  # the replay side: the crop this world took
    with pytest.raises(ConfigError, match="not taken"):
        wa.view(cell, 5)
    wa.close()
    wb.close()


def test_observations_are_free_cells_in_line_of_sight(world: World3D) -> None:
    for pos in [(1, 1), (4, 4), (6, 2)]:
        obs = world.sense(pos)
        allowed = {tuple(c) for c in visibility(world.floor_plan, 1).cells(pos).tolist()}
        got = {tuple(c) for c in obs.cells.tolist()}
        assert got <= allowed and pos not in got  # the camera's own cell is not observed
        assert set(obs.object_cells) <= {c for c, d in zip(got, obs.detected, strict=True) if d}
        real = {c.cell for c in world.scenario.candidates}
        assert set(obs.object_cells) <= real


def test_observed_cells_respect_walls_on_a_map(engine: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "wall.txt"
    path.write_text(WALL_MAP)
    p = _preset(f"world.map={path}", "world.start=3,4", "world.n_candidates=4", "sensor.radius=5")
    w = make_world(p, 0)
    try:
        obs = w.sense((3, 4))
        cells = {tuple(c) for c in obs.cells.tolist()}
        assert all(w.floor_plan.is_free(c) for c in cells)
        behind = {(x, y) for x in (7, 8) for y in (3, 4, 5)}  # hidden by the wall
        assert not cells & behind
        assert {(1, 4), (5, 4), (3, 7), (3, 1)} <= cells  # this side of the wall is seen
        los = {tuple(c) for c in visibility(w.floor_plan, 5).cells((3, 4)).tolist()}
        assert cells <= los
    finally:
        w.close()


def test_the_camera_crops_the_frame_and_never_renders(world: World3D) -> None:
    for pos in [(1, 1), (4, 4), (6, 2), (2, 6), (6, 6), (1, 4)]:
        obs = world.sense(pos)
        for cell in obs.object_cells:
            view, box = world.box_of(cell)
            frame = world.frame
            assert frame is not None
            boxes = [
                d.box
                for d, c in zip(frame.detections, frame.cells, strict=True)
                if c == cell and d.entity is not None
            ]
            area = (box[2] - box[0]) * (box[3] - box[1])
            assert all((b[2] - b[0]) * (b[3] - b[1]) <= area for b in boxes)  # the larger box
            image, blur, _, _ = world.camera(cell, 1)
            expected = crop(frame.panorama.rgb[view], box, size=world.preset.world.image_size)
            np.testing.assert_array_equal(image, expected)
            assert blur == 0.0
            return
    pytest.fail("no object detected from six cells")


def test_camera_of_an_undetected_object_is_refused(world: World3D) -> None:
    obs = world.sense((1, 1))
    other = [c.cell for c in world.scenario.candidates if c.cell not in obs.object_cells]
    with pytest.raises(ConfigError, match="not detected"):
        world.camera(other[0])


def test_unproject_inverts_the_projection() -> None:
    view = View(np.array([1.5, 0.6, 2.5]), 0.7, 73.74, 160, 120)
    pts = np.array([[4.0, 0.1, 1.0], [2.2, 1.4, 0.3], [5.0, 0.0, -1.0]])
    u, v, z = project_points(view, pts)
    back = np.array(
        [unproject(view, float(a), float(b), float(c)) for a, b, c in zip(u, v, z, strict=True)]
    )
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_engine3d_settings_are_checked_and_late() -> None:
    for name, preset in PRESETS.items():
        assert "engine3d" not in preset.to_dict(), name  # config.json and traces unchanged
    p = apply_overrides(get_preset("quick"), ["engine3d.views=6", "engine3d.cell_size_m=0.5"])
    assert p.engine3d == Engine3DConfig(views=6, cell_size_m=0.5)
    assert Preset.from_dict(p.to_dict()) == p
    assert Engine3DConfig().max_range(1) == pytest.approx(2**0.5, abs=1e-5)
    for bad in ("engine3d.views=2", "engine3d.views=13", "engine3d.cell_size_m=0.1",
                "engine3d.cell_size_m=6", "engine3d.cam_height_m=2.5"):  # fmt: skip
        with pytest.raises(ConfigError) as info:
            apply_overrides(get_preset("quick"), [bad])
        assert "\n" not in str(info.value) and bad.split("=")[0] in str(info.value)


def test_a_vocabulary_the_engine_cannot_show_is_one_line(engine: ModuleType) -> None:
    with pytest.raises(ConfigError) as info:
        make_world(apply_overrides(get_preset("quick"), ["world.engine=miniworld"]), 0)
    msg = str(info.value)
    assert (
        "\n" not in msg
        and "cannot show" in msg
        and "duckie" in msg
        and "world.vocabulary=3d" in msg
    )


def test_an_episode_ends_in_a_declaration_and_replays(engine: ModuleType, tmp_path: Path) -> None:
    from vlmsearch.episode import run_episode
    from vlmsearch.replay import replay_from_result, write_animation, write_html
    from vlmsearch.replay.images import query_images

    p = apply_overrides(
        get_preset("quick"),
        [
            "world.engine=miniworld",
            f"world.vocabulary={COLOUR_VOCAB}",
            "world.hard_fraction=0",
            "world.width=8",
            "world.height=8",
            "world.n_candidates=4",
            "search.t_max=60",
            "backend.kind=embedded-ideal",
        ],
    )
    res = run_episode(p, seed=1, record_trace=True)
    assert res.declared_cell is not None and res.steps < 60, res
    assert res.vlm_queries > 0
    replay = replay_from_result(res)
    assert all(rec.first_person is not None for rec in replay.steps)
    imgs = query_images(replay)
    assert imgs.note is None and len(imgs.images) == imgs.n_queries  # recropped, digests match
    page = write_html(replay, tmp_path / "r.html").read_text()
    assert "panoramaNodes" in page and '"jpeg":"' in page and "__REPLAY_3D" not in page
    gif = write_animation(replay, tmp_path / "r.gif", max_frames=3)
    assert gif.stat().st_size > 0


def test_a_grid_page_has_no_panorama(tmp_path: Path) -> None:
    from vlmsearch.episode import run_episode
    from vlmsearch.replay import replay_from_result, write_html

    sets = ["world.width=6", "world.height=6", "world.n_candidates=2", "search.t_max=5"]
    p = apply_overrides(get_preset("quick"), sets)
    replay = replay_from_result(run_episode(p, seed=0, record_trace=True))
    assert all(rec.first_person is None for rec in replay.steps)
    page = write_html(replay, tmp_path / "g.html", images=False).read_text()
    assert "panorama" not in page and "__REPLAY_3D" not in page
    assert "first_person" not in replay.steps[0].to_dict()


def test_the_3d_gym_environment_passes_check_env(engine: ModuleType) -> None:
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import vlmsearch.env  # noqa: F401 (registers the environments)

    env = gymnasium.make("vlmsearch/TargetSearch3D-v0", preset="quick")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=2)
    e = Engine3DConfig()
    assert obs["panorama"].shape == (e.views, e.frame_height, e.frame_width, 3)
    assert obs["panorama"].dtype == np.uint8 and obs["panorama"].any()
    env.close()


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    from vlmsearch.cli import main

    code = main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(
    ("sets", "words"),
    [
        (["engine3d.views=2"], ["engine3d.views"]),
        (["engine3d.cell_size_m=0.1"], ["engine3d.cell_size_m"]),
        (["world.vocabulary=paper"], ["cannot show", "world.vocabulary=3d"]),
    ],
)
def test_bad_3d_input_is_one_line_exit_2(
    sets: list[str], words: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    engine: ModuleType,
) -> None:  # fmt: skip
    argv = ["episode", "--preset", "quick", "--set", "world.engine=miniworld"]
    for s in sets:
        argv += ["--set", s]
    code, lines = _cli([*argv, "--trace", str(tmp_path / "t.jsonl")], capsys)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("vlmsearch: error: ") and all(w in lines[0] for w in words)
    assert list(tmp_path.iterdir()) == []


def test_a_missing_engine_is_one_line_exit_2(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    def no_egl() -> Any:
        raise Engine3DError("the 3D world cannot start: EGL is missing (apt-get install libegl1)")

    monkeypatch.setattr(scene_module, "_engine_module", no_egl)
    argv = ["episode", "--preset", "quick", "--set", "world.engine=miniworld",
            "--set", "world.vocabulary=3d", "--trace", str(tmp_path / "t.jsonl")]  # fmt: skip
    code, lines = _cli(argv, capsys)
    assert code == 2 and len(lines) == 1 and "libegl1" in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def _first_person(**changes: Any) -> dict[str, Any]:
    from vlmsearch.records import encode_image

    strip = np.zeros((6, 16, 3), np.uint8)
    strip[:, 8:] = 200
    d = {
        "views": 2,
        "width": 8,
        "height": 6,
        "jpeg": encode_image(strip, "JPEG"),
        "boxes": [{"view": 1, "box": [1.0, 1.0, 4.5, 5.0], "cell": [2, 3], "object": True}],
        "crops": [{"cell": [2, 3], "png": encode_image(np.full((4, 4, 3), 7, np.uint8))}],
    }
    return {**d, **changes}


def test_a_first_person_record_round_trips_and_decodes() -> None:
    from vlmsearch.records import FirstPersonRecord, decode_image

    rec = FirstPersonRecord.from_dict(_first_person(), (5, 5))
    assert FirstPersonRecord.from_dict(rec.to_dict(), (5, 5)) == rec
    rgb = rec.rgb()
    assert rgb.shape == (2, 6, 8, 3) and rgb[0].max() < 30 and rgb[1].min() > 170
    crop_png = rec.crops[0][1]
    np.testing.assert_array_equal(decode_image(crop_png, (4, 4), "crop"), 7)  # lossless


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"views": 13}, "out of range"),
        ({"jpeg": "not base64!"}, "not base64"),
        ({"boxes": [{"view": 2, "box": [0, 0, 1, 1], "cell": [0, 0], "object": True}]}, "view 2"),
        ({"boxes": [{"view": 0, "box": [0, 0, 9, 1], "cell": [0, 0], "object": True}]}, "inside"),
        ({"boxes": [{"view": 0, "box": [0, 0, 1, 1], "cell": [9, 0], "object": True}]}, "cell"),
        ({"boxes": [{"view": 0, "box": [0, 0, 1, 1], "cell": [0, 0], "object": 1}]}, "boolean"),
        ({"crops": [{"cell": [0, 0], "png": 5}]}, "not text"),
    ],
)
def test_a_malformed_first_person_record_is_one_trace_error(
    changes: dict[str, Any], words: str
) -> None:
    from vlmsearch.records import FirstPersonRecord, TraceError

    with pytest.raises(TraceError, match=words):
        FirstPersonRecord.from_dict(_first_person(**changes), (5, 5))


def test_a_panorama_of_the_wrong_size_does_not_decode() -> None:
    from vlmsearch.records import FirstPersonRecord, TraceError

    rec = FirstPersonRecord.from_dict(_first_person(width=7), (5, 5))
    with pytest.raises(TraceError, match="not a 14x6"):
        rec.rgb()


def test_engine3d_detector_defaults_are_the_detector_models() -> None:
    """`Engine3DConfig`'s ``detector_*`` fields copy `DetectorConfig`'s defaults (the config
    layer cannot import the detector); the two must not drift apart."""
    from vlmsearch.world3d.detector import DetectorConfig

    e, d = Engine3DConfig(), DetectorConfig()
    pairs = {
        "detector_min_share": d.min_share,
        "detector_p_max": d.p_max,
        "detector_half_distance_m": d.half_distance,
        "detector_steepness": d.steepness,
        "detector_share_exponent": d.share_exponent,
        "detector_false_alarm_rate": d.false_alarm_rate,
        "detector_box_noise": d.box_noise,
    }
    assert {k: getattr(e, k) for k in pairs} == pairs
