"""world.maps: ROS map_server YAML, plain images, text maps, built-in plans; `vlmsearch map`."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vlmsearch.cli import main
from vlmsearch.errors import MapError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import (
    IMAGE_WALL_BELOW,
    MAX_MAP_SIDE,
    builtin_maps,
    default_start,
    free_regions,
    load_map,
    parse_text_map,
)

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "maps"
ROOM_YAML = FIXTURES / "room.yaml"

#: tests/fixtures/maps/room.pgm as drawn: '#' 0 (occupied), '.' 254 (free), '?' 205 (unknown)
ROOM = [
    "############",
    "#.......???#",
    "#.......???#",
    "#..........#",
    "#..........#",
    "#...#......#",
    "#..........#",
    "#..........#",
    "#..........#",
    "############",
]

YAML_KEYS = {
    "image": "room.pgm",
    "resolution": "0.05",
    "origin": "[-1.5, 2.0, 0.0]",
    "negate": "0",
    "occupied_thresh": "0.65",
    "free_thresh": "0.196",
}


def _free_xy(rows: list[str], free: str = ".") -> np.ndarray:
    """(W, H) free mask [x, y] of a picture whose first row is the top (y = H - 1)."""
    grid = np.array([[c in free for c in r] for r in rows], dtype=bool)
    return grid[::-1].T


def _yaml(folder: Path, image: str | None = "room.pgm", **over: str | None) -> Path:
    keys = {**YAML_KEYS, "image": image, **over}
    text = "".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None)
    path = folder / "map.yaml"
    path.write_text(text)
    return path


def _png(path: Path, pixels: np.ndarray, mode: str | None = None) -> Path:
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), mode=mode).save(path)
    return path


# -- ROS map_server -----------------------------------------------------------------------------


def test_ros_fixture_loads_with_unknown_as_wall_and_its_frame() -> None:
    plan = load_map(str(ROOM_YAML))
    assert plan.shape == (12, 10)
    np.testing.assert_array_equal(plan.free, _free_xy(ROOM))
    assert not plan.is_free((9, 8))  # '?' (205 grey, unknown) in the top-right corner
    assert not plan.is_free((4, 4))  # the occupied pixel on image row 5: y = 10 - 1 - 5
    assert plan.is_free((1, 8)) and plan.is_free((10, 1))
    assert plan.resolution == 0.05 and plan.origin == (-1.5, 2.0, 0.0)
    assert plan.to_metres((0, 0)) == pytest.approx((-1.5 + 0.025, 2.0 + 0.025))
    assert plan.to_metres((11, 9)) == pytest.approx((-1.5 + 0.575, 2.0 + 0.475))
    assert plan.name == str(ROOM_YAML)


def test_ros_image_path_is_relative_to_the_yaml_and_may_be_absolute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # not the YAML's folder
    a = load_map(str(_yaml(tmp_path, image=str(FIXTURES / "room.pgm"))))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "room.pgm").write_bytes((FIXTURES / "room.pgm").read_bytes())
    b = load_map(str(_yaml(tmp_path, image="sub/room.pgm")))
    np.testing.assert_array_equal(a.free, b.free)
    np.testing.assert_array_equal(a.free, _free_xy(ROOM))


def test_ros_negate_reads_dark_as_free(tmp_path: Path) -> None:
    plan = load_map(str(_yaml(tmp_path, image=str(FIXTURES / "room.pgm"), negate="1")))
    # p = v / 255: black (0) is free, 254 occupied, 205 (p 0.80 > 0.65) occupied
    np.testing.assert_array_equal(plan.free, _free_xy(ROOM, free="#"))


def test_ros_thresholds_decide_free_occupied_and_unknown(tmp_path: Path) -> None:
    grey = np.array([[255, 128, 127, 60, 0]], dtype=np.uint8)  # p = (255 - v) / 255
    _png(tmp_path / "strip.png", grey)
    plan = load_map(str(_yaml(tmp_path, "strip.png", free_thresh="0.5", occupied_thresh="0.75")))
    # p: 0, 0.498, 0.502 (unknown), 0.765 (occupied), 1
    assert plan.free[:, 0].tolist() == [True, True, False, False, False]


def test_ros_trinary_and_scale_treat_transparency_as_map_server(tmp_path: Path) -> None:
    rgba = np.array(
        [[[255, 255, 255, 255], [255, 255, 255, 0], [255, 255, 255, 250], [0, 0, 0, 255]]],
        dtype=np.uint8,
    )
    _png(tmp_path / "a.png", rgba, "RGBA")
    # trinary averages alpha in: (3 * 255 + 250) / 4 = 253.75 -> p 0.005 free; alpha 0 ->
    # 191.25 -> p 0.25, unknown -> wall
    trinary = load_map(str(_yaml(tmp_path, "a.png", mode="trinary")))
    assert trinary.free[:, 0].tolist() == [True, False, True, False]
    (tmp_path / "b.png").write_bytes((tmp_path / "a.png").read_bytes())
    scale = load_map(str(_yaml(tmp_path, "b.png", mode="scale")))  # not opaque: unknown
    assert scale.free[:, 0].tolist() == [True, False, False, False]


def test_ros_scale_partial_occupancy_is_not_free(tmp_path: Path) -> None:
    _png(tmp_path / "s.png", np.array([[254, 180, 10]], dtype=np.uint8))  # p 0.004, 0.29, 0.96
    plan = load_map(str(_yaml(tmp_path, "s.png", mode="scale")))
    assert plan.free[:, 0].tolist() == [True, False, False]


def test_ros_raw_mode_reads_occupancy_percent(tmp_path: Path) -> None:
    _png(tmp_path / "r.png", np.array([[0, 10, 19, 20, 50, 100, 255]], dtype=np.uint8))
    plan = load_map(str(_yaml(tmp_path, "r.png", mode="raw", negate="1")))  # raw: no negate
    # free below free_thresh (19.6 %); 255 is unknown
    assert plan.free[:, 0].tolist() == [True, True, True, False, False, False, False]


def test_ros_16_bit_png_scales_to_8_bit(tmp_path: Path) -> None:
    Image.fromarray(np.array([[65535, 0, 32768]], dtype=np.uint16)).save(tmp_path / "w.png")
    plan = load_map(str(_yaml(tmp_path, "w.png")))
    assert plan.free[:, 0].tolist() == [True, False, False]


# -- plain images -------------------------------------------------------------------------------


def test_plain_image_threshold_and_orientation(tmp_path: Path) -> None:
    grey = np.full((3, 4), 255, dtype=np.uint8)
    grey[0, 0] = IMAGE_WALL_BELOW - 1  # top-left pixel: darker than 50 % grey -> wall
    grey[2, 3] = IMAGE_WALL_BELOW  # bottom-right: 50 % grey -> free
    grey[2, 0] = 0
    plan = load_map(str(_png(tmp_path / "m.png", grey)))
    assert plan.shape == (4, 3) and plan.resolution == 1.0 and plan.origin == (0, 0, 0)
    assert not plan.is_free((0, 2)) and not plan.is_free((0, 0))
    assert plan.is_free((3, 0)) and plan.n_free == 10


@pytest.mark.parametrize("suffix", [".png", ".bmp", ".pgm", ".jpg"])
def test_plain_image_formats(tmp_path: Path, suffix: str) -> None:
    rgb = np.full((16, 20, 3), 250, dtype=np.uint8)
    rgb[4:12, 8:10] = (10, 20, 30)  # a dark wall bar
    img = Image.fromarray(rgb).convert("L") if suffix == ".pgm" else Image.fromarray(rgb)
    img.save(tmp_path / f"m{suffix}", quality=95) if suffix == ".jpg" else img.save(
        tmp_path / f"m{suffix}"
    )
    plan = load_map(str(tmp_path / f"m{suffix}"))
    want = np.ones((20, 16), dtype=bool)
    want[8:10, 4:12] = False  # x columns 8..9, y = 15 - rows 4..11
    np.testing.assert_array_equal(plan.free, want)


def test_plain_image_colour_is_the_channel_mean_and_transparent_is_wall(tmp_path: Path) -> None:
    rgba = np.array(
        [[[255, 0, 0, 255], [255, 255, 0, 255], [255, 255, 255, 100], [255, 255, 255, 200]]],
        dtype=np.uint8,
    )
    plan = load_map(str(_png(tmp_path / "c.png", rgba, "RGBA")))
    # red mean 85 -> wall; yellow 170 -> free; mostly transparent -> wall; opaque-ish -> free
    assert plan.free[:, 0].tolist() == [False, True, False, True]


# -- text maps ----------------------------------------------------------------------------------


def test_text_map_orientation_comments_and_resolution() -> None:
    text = "; a comment\n; Resolution: 0.25\n##.\n...\n\n"
    plan = parse_text_map(text, "t")
    assert plan.shape == (3, 2) and plan.resolution == 0.25
    assert not plan.is_free((0, 1)) and plan.is_free((2, 1)) and plan.is_free((0, 0))
    assert plan.to_metres((2, 1)) == pytest.approx((0.625, 0.375))
    assert parse_text_map("..\n", "u").resolution == 1.0


def test_text_map_file_loads(tmp_path: Path) -> None:
    (tmp_path / "m.txt").write_text("; resolution: 0.5\n#..\n...\n")
    plan = load_map(str(tmp_path / "m.txt"))
    assert plan.resolution == 0.5 and plan.n_free == 5


# -- built-in plans -----------------------------------------------------------------------------


def test_builtins_exist_and_fit_the_brief() -> None:
    assert {"apartment", "office", "warehouse"} <= set(builtin_maps())
    for name in builtin_maps():
        plan = load_map(f"builtin:{name}")
        w, h = plan.shape
        assert 40 <= w <= 100 and 40 <= h <= 100, name
        assert 0.05 <= plan.resolution <= 1.0 and plan.resolution != 1.0, name  # metres
        assert plan.is_free((w // 2, h // 2)), name  # the default start is the centre
        assert default_start(plan) == (w // 2, h // 2)
        assert plan.component_of((w // 2, h // 2)).sum() == plan.n_free, name  # one region
        _, sizes = free_regions(plan)
        assert sizes.tolist() == [plan.n_free]
        f = plan.free  # no diagonal one-cell gap: free cells meeting only at a wall corner
        a, b, c, d = f[:-1, :-1], f[1:, 1:], f[:-1, 1:], f[1:, :-1]
        assert not ((a & b & ~c & ~d) | (c & d & ~a & ~b)).any(), name
        assert 0.4 < plan.n_free / (w * h) < 0.9, name  # rooms with walls, not open space
        assert load_map(f"builtin:{name}") is plan  # cached


def test_builtin_files_are_what_the_generator_writes(capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("make_maps", ROOT / "tools/make_builtin_maps.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--check"]) == 0, capsys.readouterr().err


def test_wheel_includes_the_builtin_plans() -> None:
    """hatch builds the wheel from `packages = ["src/vlmsearch"]`: every file under it that
    git tracks goes in (the vocabularies' TOMLs the same way); nothing may ignore maps/."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert cfg["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"] == ["src/vlmsearch"]
    ignore = (ROOT / ".gitignore").read_text().split()
    assert not any(p in ignore for p in ("*.txt", "maps/", "maps"))


# -- caching ------------------------------------------------------------------------------------


def test_cache_follows_the_file_modification_time(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    path.write_text("...\n")
    a = load_map(str(path))
    assert load_map(str(path)) is a
    path.write_text("#..\n")
    os.utime(path, ns=(10**18, 10**18))
    assert load_map(str(path)).n_free == 2
    yaml = _yaml(tmp_path, "i.png")
    _png(tmp_path / "i.png", np.full((2, 2), 255))
    assert load_map(str(yaml)).n_free == 4
    _png(tmp_path / "i.png", np.array([[255, 0], [255, 255]]))
    os.utime(tmp_path / "i.png", ns=(10**18, 10**18))  # the image changed, the YAML not
    assert load_map(str(yaml)).n_free == 3


# -- bad input ----------------------------------------------------------------------------------


def _one_line(exc: pytest.ExceptionInfo[MapError]) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg and "Traceback" not in msg
    return msg


BAD_YAML = {
    "malformed": ("image: [room.pgm\n", "malformed"),
    "not a mapping": ("- image\n- resolution\n", "not a mapping"),
    "empty": ("", "not a mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD_YAML))
def test_malformed_yaml(tmp_path: Path, case: str) -> None:
    text, words = BAD_YAML[case]
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapError) as exc:
        load_map(str(tmp_path / "m.yaml"))
    assert words in _one_line(exc)


@pytest.mark.parametrize("key", sorted(YAML_KEYS))
def test_yaml_missing_key(tmp_path: Path, key: str) -> None:
    with pytest.raises(MapError) as exc:
        image = None if key == "image" else str(FIXTURES / "room.pgm")
        load_map(str(_yaml(tmp_path, image, **{k: None for k in [key] if k != "image"})))
    assert f"lacks {key}" in _one_line(exc)


@pytest.mark.parametrize(
    ("over", "words"),
    [
        ({"free_thresh": "0.7"}, "free_thresh < occupied_thresh"),
        ({"occupied_thresh": "1.5"}, "<= 1"),
        ({"free_thresh": "-0.1"}, "0 <= free_thresh"),
        ({"free_thresh": "abc"}, "free_thresh must be a number"),
        ({"occupied_thresh": "true"}, "occupied_thresh must be a number"),
        ({"resolution": "0"}, "resolution must be positive"),
        ({"resolution": "-0.05"}, "resolution must be positive"),
        ({"resolution": ".nan"}, "resolution must be a number"),
        ({"origin": "[0, 0]"}, "origin must be [x, y, yaw]"),
        ({"origin": "zero"}, "origin must be [x, y, yaw]"),
        ({"negate": "2"}, "negate must be 0 or 1"),
        ({"mode": "fancy"}, "mode must be one of trinary, scale, raw"),
        ({"image": "''"}, "image must be a file name"),
        ({"image": "nope.pgm"}, "does not exist"),
    ],
)
def test_yaml_bad_values(tmp_path: Path, over: dict[str, str], words: str) -> None:
    image = over.pop("image", str(FIXTURES / "room.pgm"))
    with pytest.raises(MapError) as exc:
        load_map(str(_yaml(tmp_path, image, **over)))
    assert words in _one_line(exc)


def test_bad_files(tmp_path: Path) -> None:
    cases: dict[str, tuple[Path, str]] = {}
    (tmp_path / "text.png").write_text("not an image")
    cases["not an image"] = (tmp_path / "text.png", "cannot read map image")
    whole = (FIXTURES / "room.pgm").read_bytes()
    (tmp_path / "cut.pgm").write_bytes(whole[: len(whole) - 40])
    cases["truncated"] = (tmp_path / "cut.pgm", "cannot read map image")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00image")
    cases["yaml not text"] = (tmp_path / "bin.yaml", "cannot read map YAML")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe..")
    cases["text not utf-8"] = (tmp_path / "bin.txt", "cannot read text map")
    (tmp_path / "m.tiff").write_bytes(b"")
    cases["unknown kind"] = (tmp_path / "m.tiff", "unknown kind '.tiff'")
    cases["missing"] = (tmp_path / "nope.yaml", "does not exist")
    (tmp_path / "dir.png").mkdir()
    cases["a folder"] = (tmp_path / "dir.png", "cannot read map image")
    _png(tmp_path / "black.png", np.zeros((4, 4)))
    cases["no free cell (image)"] = (tmp_path / "black.png", "has no free cell")
    (tmp_path / "walls.txt").write_text("###\n###\n")
    cases["no free cell (text)"] = (tmp_path / "walls.txt", "has no free cell")
    (tmp_path / "ragged.txt").write_text("...\n..\n")
    cases["ragged"] = (tmp_path / "ragged.txt", "row 2 has 2 cells")
    (tmp_path / "chars.txt").write_text("..x\n")
    cases["bad chars"] = (tmp_path / "chars.txt", "use '#' for a wall")
    (tmp_path / "res.txt").write_text("; resolution: -1\n..\n")
    cases["bad resolution"] = (tmp_path / "res.txt", "resolution must be positive")
    (tmp_path / "res2.txt").write_text("; resolution: fine\n..\n")
    cases["resolution not a number"] = (tmp_path / "res2.txt", "is not a number")
    (tmp_path / "empty.txt").write_text("; only a comment\n")
    cases["empty text"] = (tmp_path / "empty.txt", "is empty")
    for case, (path, words) in cases.items():
        with pytest.raises(MapError) as exc:
            load_map(str(path))
        assert words in _one_line(exc), case
    _yaml(tmp_path, "black.png")
    with pytest.raises(MapError, match="has no free cell"):
        load_map(str(tmp_path / "map.yaml"))


@pytest.mark.parametrize("spec", ["", "  ", "builtin:nope", "builtin:"])
def test_bad_specs(spec: str) -> None:
    with pytest.raises(MapError) as exc:
        load_map(spec)
    _one_line(exc)


@pytest.mark.parametrize("size", [(MAX_MAP_SIDE + 1, 1), (1, MAX_MAP_SIDE + 1)])
def test_image_over_the_limit_is_refused_before_decoding(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, size: tuple[int, int]
) -> None:
    from PIL import ImageFile

    Image.new("1", size, 1).save(tmp_path / "big.png")
    _yaml(tmp_path, "big.png")

    def no_decode(self: object) -> None:
        raise AssertionError("decoded the pixels of an oversized image")

    monkeypatch.setattr(ImageFile.ImageFile, "load", no_decode)
    for path in (tmp_path / "big.png", tmp_path / "map.yaml"):
        with pytest.raises(MapError) as exc:
            load_map(str(path))
        assert f"{size[0]}x{size[1]} pixels; the largest map is 4096x4096" in _one_line(exc)


def test_image_at_the_limit_loads(tmp_path: Path) -> None:
    Image.new("1", (MAX_MAP_SIDE, 2), 1).save(tmp_path / "edge.png")
    assert load_map(str(tmp_path / "edge.png")).shape == (MAX_MAP_SIDE, 2)


# -- free regions -------------------------------------------------------------------------------


def test_free_regions_are_numbered_largest_first() -> None:
    plan = parse_text_map("..#...\n..#...\n###...\n.#....\n", "r")
    labels, sizes = free_regions(plan)
    assert sizes.tolist() == [13, 4, 1]
    assert labels[3, 0] == 0 and labels[0, 3] == 1 and labels[0, 0] == 2
    assert (labels[~plan.free] == -1).all()
    # two free cells touching only at a corner between two walls: two regions (no squeeze)
    diag = FloorPlan(np.array([[True, False], [False, True]]))
    assert free_regions(diag)[1].tolist() == [1, 1]


# -- the CLI ------------------------------------------------------------------------------------


def test_cli_map_show_writes_a_png_and_one_summary_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "office.png"
    assert main(["map", "show", "builtin:office", "-o", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    plan = load_map("builtin:office")
    assert "\n" not in line
    assert line.startswith("builtin:office: 60x40 cells, 30 m x 20 m at 0.5 m/cell, ")
    assert f"{plan.n_free} free cells, 1 free region" in line and str(out) in line
    img = Image.open(out)
    assert img.format == "PNG" and img.size[0] > 300


def test_cli_map_show_counts_cut_off_regions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "two.txt").write_text("; resolution: 0.5\n.....#..\n.....#..\n.....#..\n")
    assert main(["map", "show", str(tmp_path / "two.txt")]) == 0
    line = capsys.readouterr().out.strip()
    assert "8x3 cells, 4 m x 1.5 m at 0.5 m/cell, 21 free cells, 2 free regions" in line
    assert "6 free cells outside the largest, 6 outside the region of the start (4, 1)" in line
    assert not list(tmp_path.glob("*.png"))


def test_cli_map_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["map", "list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == [f"builtin:{n}" for n in builtin_maps()]
    assert any("40x40 cells, 12 m x 12 m" in ln and "flat" in ln for ln in lines)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["builtin:nope"], "unknown built-in map 'nope'"),
        ([str(FIXTURES / "nope.yaml")], "does not exist"),
        ([str(FIXTURES / "room.pgm"), "--out", "OUT.jpg"], "must end in .png"),
        ([str(ROOM_YAML), "--out", "."], "must end in .png"),
        ([str(ROOM_YAML), "--out", "sub.png/"], "is a folder"),
        ([str(ROOM_YAML), "--out", "nofolder/x/../m.png", "--dpi", "9"], "--dpi"),
    ],
)
def test_cli_map_show_bad_input_is_one_line_exit_2_no_file(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    words: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub.png").mkdir()
    if "--out" not in argv:
        argv = [*argv, "-o", "m.png"]
    assert main(["map", "show", *argv]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vlmsearch: error: "), cap.err
    assert words in lines[0] and cap.out == ""
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["sub.png"]  # nothing written


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX permissions")
def test_cli_map_show_unwritable_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert main(["map", "show", "builtin:office", "-o", str(locked / "m.png")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
