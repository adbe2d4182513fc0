"""Whole episodes on floor plans: a ROS map_server pair, the built-in plans, unknown counts
and teams on a map, through the library and the command line (issue 27)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.episode import run_episode
from vlmsearch.world.layout import world_layout
from vlmsearch.world.visibility import line_of_sight

ROS = Path(__file__).resolve().parent / "fixtures" / "maps" / "room.yaml"


def _walk_is_legal(result, preset) -> None:
    """Every recorded position is free and every step a move the map allows."""
    plan = world_layout(preset).plan
    assert result.trace is not None
    cells = [tuple(s.position) for s in result.trace]
    assert all(plan.is_free(c) for c in cells)
    for a, b in itertools.pairwise(cells):
        move = (b[0] - a[0], b[1] - a[1])
        assert move == (0, 0) or plan.can_move(a, move), (a, b)


def test_an_eig_episode_on_a_ros_map_pair_converges_and_stays_on_free_cells() -> None:
    preset = get_preset("paper").with_overrides(world={"map": str(ROS), "n_candidates": 3})
    result = run_episode(preset, seed=0, record_trace=True)
    assert result.converged and result.steps < 200
    _walk_is_legal(result, preset)
    assert result.header is not None and result.header.map is not None
    from vlmsearch.records import decode_map

    # the trace carries the map: a replay draws the walls without the map files
    assert decode_map(result.header.map, 1024) == world_layout(preset).plan


def test_unknown_count_on_a_map_spreads_the_prior_over_free_cells() -> None:
    preset = get_preset("quick").with_overrides(
        world={"map": "builtin:apartment", "n_candidates": 4},
        search={"candidate_count": "unknown", "count_prior": "uniform:1,8", "t_max": 120},
    )
    result = run_episode(preset, seed=1, record_trace=True)
    _walk_is_legal(result, preset)
    assert result.steps <= 120


def test_a_team_on_a_map_moves_only_where_the_map_allows() -> None:
    preset = get_preset("quick").with_overrides(
        world={"map": "builtin:office"}, team={"robots": 3}, search={"t_max": 60}
    )
    result = run_episode(preset, seed=2, record_trace=True)
    assert result.robots == 3 and result.trace is not None
    plan = world_layout(preset).plan
    for step in result.trace:
        for robot in step.robots:
            assert plan.is_free(tuple(robot.position))


def test_detections_only_in_line_of_sight_along_an_eig_episode() -> None:
    preset = get_preset("paper").with_overrides(
        world={"map": "builtin:warehouse"}, sensor={"radius": 2}, search={"t_max": 80}
    )
    result = run_episode(preset, seed=4, record_trace=True)
    plan = world_layout(preset).plan
    assert result.trace is not None
    for s in result.trace:
        for q in s.queries:
            assert line_of_sight(plan.free, tuple(s.position), tuple(q.cell))
    _walk_is_legal(result, preset)


def test_episode_cli_on_a_builtin_map_writes_a_replay_with_walls(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.html"
    args = ["episode", "--set", "world.map=builtin:apartment", "--set", "search.t_max=60"]
    assert main([*args, "--seed", "1", "--replay", str(out)]) == 0
    text = capsys.readouterr().out
    assert "map builtin:apartment: 40x40 cells of 0.3 m" in text
    page = out.read_text(encoding="utf-8")
    assert "builtin:apartment" in page


def test_a_study_on_a_map_file_refuses_to_resume_after_the_map_changed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    room = tmp_path / "room.txt"
    room.write_text("#" * 12 + "\n" + ("#" + "." * 10 + "#\n") * 8 + "#" * 12 + "\n")
    out = tmp_path / "study"
    args = ["study", "search", "--preset", "quick", "--set", f"world.map={room}"]
    args += ["--set", "search.t_max=20", "--conditions", "random", "--trials", "1"]
    args += ["--executor", "serial", "--out", str(out)]
    assert main(args) == 0
    import json

    config = json.loads((out / "config.json").read_text())
    assert list(config["maps"]) == [str(room)] and len(config["maps"][str(room)]) == 64
    assert main(args) == 0  # the same map: resumes (nothing to run)
    capsys.readouterr()
    room.write_text(room.read_text().replace("#.", "##", 1))  # one more wall
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "maps" in err and len(err.splitlines()) == 1
