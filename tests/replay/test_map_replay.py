"""A trace of an episode on a floor plan carries the map, and every replay view draws its walls."""

from __future__ import annotations

import base64
import itertools
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlmsearch.episode import EpisodeResult, trace_records
from vlmsearch.records import MAX_SIDE, TraceError, decode_map, map_entry
from vlmsearch.replay import load_trace, render_html, write_animation
from vlmsearch.replay.trace import replay_from_records
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.simulator import World
from vlmsearch.world.visibility import visibility

WALL = (31, 41, 55)  # #1f2937, the viewers' wall colour


def _records(res: EpisodeResult) -> list[dict[str, Any]]:
    return json.loads(json.dumps(trace_records(res)))


def test_map_entry_round_trips_and_is_absent_on_the_open_grid() -> None:
    rng = np.random.default_rng(0)
    plan = FloorPlan(rng.random((37, 23)) > 0.3, 0.05, (1.0, -2.0, 0.5), "builtin:x")
    entry = json.loads(json.dumps(map_entry(plan)))
    back = decode_map(entry, MAX_SIDE)
    assert back == plan and back.name == plan.name and back.resolution == 0.05
    assert np.array_equal(back.free, plan.free) and back.origin == plan.origin
    n_bytes = -(-37 * 23 // 8)
    assert len(entry["free"]) == 4 * -(-n_bytes // 3)  # packed bits, not a list
    assert map_entry(None) is None


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda e: e.update(digest="0" * 64), "digest"),
        (lambda e: e.update(free=e["free"][:-4]), "bits"),
        (lambda e: e.update(free="!" * len(e["free"])), "base64"),
        (lambda e: e.update(shape=[5, 5]), "bits"),
        (lambda e: e.update(shape=[0, 5]), "shape"),
        (lambda e: e.update(resolution=-1), "resolution"),
        (lambda e: e.update(origin=[0, 0]), "origin"),
        (lambda e: e.update(encoding="png"), "encoding"),
        (lambda e: e.update(free=base64.b64encode(b"\xff" * 2).decode()), "stray bits"),
    ],
)
def test_a_bad_map_entry_is_one_line(edit: Any, message: str) -> None:
    plan = FloorPlan(np.array([[True, False, True], [True, True, True], [False, True, True]]))
    entry = map_entry(plan)
    assert entry is not None
    edit(entry)
    with pytest.raises(TraceError, match=message) as err:
        decode_map(entry, MAX_SIDE)
    assert "\n" not in str(err.value)


def test_open_grid_trace_has_no_map(episode: EpisodeResult) -> None:
    head = _records(episode)[0]
    assert "map" not in head and "map" not in head["preset"]["world"]
    assert replay_from_records(_records(episode)).floor_plan is None


def test_a_map_episode_trace_round_trips(map_episode: EpisodeResult, map_trace: Path) -> None:
    rep = load_trace(map_trace)
    world = World(_preset(map_episode), map_episode.seed)
    plan = rep.floor_plan
    assert plan is not None and plan == world.floor_plan and not plan.is_open
    assert rep.shape == plan.shape == world.scenario.shape
    assert plan.name == world.floor_plan.name
    # the robot went around the walls: every position free, every move feasible
    cells = [s.position for s in rep.steps]
    assert all(plan.is_free(c) for c in cells)
    assert all(
        plan.can_move(a, (b[0] - a[0], b[1] - a[1])) for a, b in itertools.pairwise(cells) if a != b
    )
    # the file's header holds the plan: the replay needs no map file
    head = json.loads(map_trace.read_text(encoding="utf-8").splitlines()[0])
    assert head["map"]["digest"] == plan.digest and head["map"]["shape"] == list(plan.shape)


def _preset(res: EpisodeResult) -> Any:
    from vlmsearch.config import Preset

    assert res.header is not None
    return Preset.from_dict(res.header.preset)


def test_replay_refuses_a_robot_inside_a_wall(map_episode: EpisodeResult) -> None:
    records = _records(map_episode)
    plan = decode_map(records[0]["map"], MAX_SIDE)
    wall = [int(v) for v in np.argwhere(~plan.free)[0]]
    records[5]["position"] = wall
    with pytest.raises(TraceError, match=r"line 6: position .* is a wall"):
        replay_from_records(records)
    records = _records(map_episode)
    records[0]["map"]["digest"] = "f" * 64
    with pytest.raises(TraceError, match=r"line 1: .*digest"):
        replay_from_records(records)


def _embedded(page: str, block: str) -> Any:
    m = re.search(rf'<script id="{block}" type="application/json">(.*?)</script>', page, re.S)
    assert m
    return json.loads(m.group(1))


def test_html_carries_the_walls_and_the_cells_in_view(map_trace: Path) -> None:
    rep = load_trace(map_trace)
    plan = rep.floor_plan
    assert plan is not None
    data = _embedded(render_html(rep, images=False), "replay-data")
    m = data["meta"]["map"]
    bits = np.unpackbits(np.frombuffer(base64.b64decode(m["free"]), np.uint8))
    assert np.array_equal(bits[: plan.free.size].reshape(plan.shape).astype(bool), plan.free)
    assert m["n_free"] == plan.n_free and m["name"] == plan.name
    assert "free" not in data["meta"]["config"]["map"]  # the bits once, not in the text dump
    vis = visibility(plan, rep.sensor_radius)
    for s, rec in zip(data["steps"], rep.steps, strict=True):
        assert s["view"] == vis.cells(rec.position).tolist()
        assert all(plan.is_free(c) for c in s["view"])


def test_open_grid_html_has_no_map_keys(trace_file: Path) -> None:
    data = _embedded(render_html(load_trace(trace_file), images=False), "replay-data")
    assert "map" not in data["meta"] and all("view" not in s for s in data["steps"])


def test_gif_frames_show_dark_walls_where_the_walls_are(map_trace: Path, tmp_path: Path) -> None:
    from PIL import Image

    from vlmsearch.replay.animate import _Painter
    from vlmsearch.replay.images import QueryImages

    rep = load_trace(map_trace)
    plan = rep.floor_plan
    assert plan is not None
    painter = _Painter(rep, QueryImages())
    frame = painter.draw(len(rep.steps) // 2)
    height = frame.shape[0]

    def pixel(img: np.ndarray, cell: tuple[int, int]) -> np.ndarray:
        x, y = painter.ax_map.transData.transform((cell[0], cell[1]))
        return img[int(height - y), int(x)].astype(int)

    robot = {s.position for s in rep.steps}
    walls = [tuple(c) for c in np.argwhere(~plan.free)]
    free = [tuple(c) for c in np.argwhere(plan.free) if tuple(c) not in robot]
    for c in walls[:: max(1, len(walls) // 25)]:
        assert np.abs(pixel(frame, c) - WALL).max() <= 3, c
    for c in free[:: max(1, len(free) // 25)]:
        assert pixel(frame, c).sum() > 400, c  # belief colours are light
    # y up, as the map's image: the top row of the text map (all wall) is drawn on top
    _, y_top = painter.ax_map.transData.transform((3, plan.shape[1] - 1))
    _, y_bottom = painter.ax_map.transData.transform((3, 0))
    assert y_top > y_bottom  # display y grows upward
    out = write_animation(rep, tmp_path / "map.gif", max_frames=3)
    with Image.open(out) as gif:
        first = np.asarray(gif.convert("RGB"))
    assert first.shape == frame.shape
    painter.draw(0)
    for c in walls[:: max(1, len(walls) // 25)]:
        assert pixel(first, c).sum() < 200, c  # dark after the GIF's palette too


def test_team_viewer_and_gif_show_the_walls(
    walled_team_records: list[dict[str, Any]], tmp_path: Path
) -> None:
    """A team trace on a plan with walls (around the cells the team used: a team on a
    map runs once every planner is wall-aware) in the team viewer and its GIF."""
    from vlmsearch.records import Trace
    from vlmsearch.replay.team import WALL_RGB, team_frames, write_team_html
    from vlmsearch.replay.team_checks import read_team_trace

    records = walled_team_records
    plan = Trace.from_records(records).header.floor_plan
    assert plan is not None and records[0]["robots"] == 2
    path = tmp_path / "team.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    header, steps = read_team_trace(path)
    assert header["map"] == records[0]["map"]
    page = write_team_html(header, steps, tmp_path / "team.html").read_text(encoding="utf-8")
    blob = page.split('id="team-data">', 1)[1].split("</script>", 1)[0]
    data = json.loads(blob)
    assert data["map"]["free"] == records[0]["map"]["free"]
    assert len(data["views"]) == len(steps) and len(data["views"][0]) == 2
    (frame,) = team_frames(header, steps, which=[3])
    cell = 12
    h = plan.shape[1]
    for x, y in np.argwhere(~plan.free):  # y up: row H - 1 - y
        px = frame[(h - 1 - y) * cell + cell // 2, x * cell + cell // 2]
        assert tuple(int(v) for v in px) == WALL_RGB
    # a robot inside a wall is refused
    wall = [int(v) for v in np.argwhere(~plan.free)[0]]
    steps[2]["positions"][1] = wall
    with pytest.raises(TraceError, match=r"line 4: a robot position .* is a wall"):
        write_team_html(header, steps, tmp_path / "bad.html")
