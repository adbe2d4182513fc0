"""The world on a floor plan: layout checks, candidates on free cells, line of sight in the
sensor and the camera, wall-aware moves, the agent's prior over free cells (issue 27)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlmsearch.config import get_preset
from vlmsearch.env.core import SearchEnv
from vlmsearch.errors import ConfigError, MapError
from vlmsearch.world.actions import Move
from vlmsearch.world.layout import world_layout
from vlmsearch.world.simulator import World
from vlmsearch.world.visibility import line_of_sight

# 12 x 8: two rooms joined by a door at x = 6, y = 3..4; a sealed room at the top right
ROOMS = """\
############
#....#.....#
#....#.....#
#..........#
#..........#
#....#######
#....#..#..#
############
"""


def _map(tmp_path: Path, text: str = ROOMS, name: str = "rooms.txt") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _preset(spec: str, **world: object):
    return get_preset("paper").with_overrides(world={"map": spec, "n_candidates": 6, **world})


def test_the_world_lives_on_the_starts_free_region(tmp_path: Path) -> None:
    lay = world_layout(_preset(_map(tmp_path)))
    assert lay.plan.shape == (12, 8)
    # the sealed room (x = 9..10, y = 1) cannot be reached: it counts as walls
    assert not lay.plan.is_free((9, 1)) and lay.dropped == 4
    assert lay.plan.is_free(lay.start)
    # the default start is the free cell nearest the centre (6, 4)
    assert lay.start == (6, 4)


def test_candidates_lie_on_free_cells_and_shape_is_the_maps(tmp_path: Path) -> None:
    spec = _map(tmp_path)
    for seed in range(20):
        world = World(_preset(spec), seed)
        assert world.scenario.shape == (12, 8)
        for c in world.scenario.candidates:
            assert world.floor_plan.is_free(c.cell)
        task = world.task()
        assert task.floor_plan is not None and task.floor_plan.shape == (12, 8)


def test_open_grid_is_unchanged_without_a_map() -> None:
    preset = get_preset("paper")
    world = World(preset, 3)
    assert world.task().floor_plan is None
    assert world.layout.plan.is_open and world.layout.start == preset.world.start_cell
    assert "map" not in preset.to_dict()["world"]


@pytest.mark.parametrize(
    ("world", "message"),
    [
        ({"start": (0, 0)}, "is a wall"),
        ({"start": (40, 3)}, "outside"),
        ({"n_candidates": 60}, "need"),
    ],
)
def test_bad_layouts_are_one_line_map_errors(tmp_path: Path, world: dict, message: str) -> None:
    with pytest.raises(MapError, match=message) as info:
        World(_preset(_map(tmp_path), **world), 0)
    assert "\n" not in str(info.value)


def test_a_boxed_in_start_is_refused(tmp_path: Path) -> None:
    boxed = "#####\n#.#.#\n##.##\n#...#\n#####\n"
    # (2, 2) in the text's middle row: its diagonals squeeze between two walls
    with pytest.raises(MapError, match="no free neighbour"):
        World(_preset(_map(tmp_path, boxed, "boxed.txt"), start=(1, 3), n_candidates=1), 0)


def test_a_region_smaller_than_the_footprint_is_refused(tmp_path: Path) -> None:
    tiny = "#####\n#..##\n#####\n"
    with pytest.raises(MapError, match="footprint"):
        World(_preset(_map(tmp_path, tiny, "tiny.txt"), n_candidates=1), 0)


def test_team_starts_on_walls_or_unreachable_are_refused(tmp_path: Path) -> None:
    spec = _map(tmp_path)
    base = _preset(spec)
    wall = base.with_overrides(team={"robots": 2, "starts": ((6, 4), (0, 0))})
    with pytest.raises(MapError, match="wall"):
        world_layout(wall)
    sealed = base.with_overrides(team={"robots": 2, "starts": ((6, 4), (9, 1))})
    with pytest.raises(MapError, match="cannot be reached"):
        world_layout(sealed)


def test_default_team_starts_are_free(tmp_path: Path) -> None:
    from vlmsearch.world.team import team_starts

    preset = _preset(_map(tmp_path)).with_overrides(team={"robots": 4})
    starts = team_starts(preset)
    plan = world_layout(preset).plan
    assert len(set(starts)) == 4 and all(plan.is_free(s) for s in starts)


def _walk(env: SearchEnv, rng: np.random.Generator, steps: int) -> list[dict]:
    """Random feasible moves: the observations the env delivers."""
    out = []
    for _ in range(steps):
        moves = env.world.floor_plan.feasible_moves(env.position)
        dx, dy = moves[int(rng.integers(len(moves)))]
        obs, *_ = env.step(Move(dx, dy))
        out.append(obs)
    return out


def test_no_detection_behind_a_wall_and_no_image_of_a_hidden_candidate(tmp_path: Path) -> None:
    spec = _map(tmp_path)
    preset = _preset(spec, n_candidates=10).with_overrides(
        sensor={"radius": 2, "p_false_alarm": 0.3}
    )
    rng = np.random.default_rng(0)
    for seed in range(4):
        env = SearchEnv(preset, seed=seed)
        obs, _ = env.reset()
        free = env.world.floor_plan.free
        for o in [obs, *_walk(env, rng, 40)]:
            pos = tuple(int(v) for v in o["position"])
            seen = np.argwhere(o["detections"] >= 0)
            for x, y in seen:  # every cell in view is free and in line of sight
                assert line_of_sight(free, pos, (int(x), int(y)))
            # and every free cell of the footprint in line of sight is in view
            for x in range(max(0, pos[0] - 2), min(12, pos[0] + 3)):
                for y in range(max(0, pos[1] - 2), min(8, pos[1] + 3)):
                    assert (o["detections"][x, y] >= 0) == line_of_sight(free, pos, (x, y))
            for v in o["views"]:
                assert line_of_sight(free, pos, tuple(int(c) for c in v["cell"]))


def test_moves_into_walls_and_squeezes_are_illegal(tmp_path: Path) -> None:
    env = SearchEnv(_preset(_map(tmp_path), start=(1, 1)), seed=0)
    env.reset()
    with pytest.raises(ConfigError, match="into a wall"):
        env.step(Move(-1, 0))
    squeeze = "########\n#......#\n#..#...#\n#...#..#\n#......#\n########\n"
    env = SearchEnv(_preset(_map(tmp_path, squeeze, "sq.txt"), start=(3, 2), n_candidates=1))
    env.reset()
    # (3, 2) -> (4, 3) passes between the walls (4, 2) and (3, 3)
    with pytest.raises(ConfigError, match="between two walls"):
        env.step(Move(1, 1))
    env.step(Move(0, -1))  # (3, 1) -> (4, 2) is a wall; along the free row is fine
    env.step(Move(1, 0))


def test_the_agents_prior_spreads_n_over_free_cells(tmp_path: Path) -> None:
    from vlmsearch.agent import Agent
    from vlmsearch.belief.observation_model import default_observation_model
    from vlmsearch.planning.base import make_planner

    spec = _map(tmp_path)
    world = World(_preset(spec), 0)
    plan = world.floor_plan

    preset = _preset(spec)
    agent = Agent(
        world.task(),
        make_planner("random"),
        sensor=preset.sensor,
        search=preset.search,
        observation_model=default_observation_model(world.task().vocabulary, 0),
    )
    p = agent.spatial.p
    assert np.all(p[~plan.free] == 0.0)
    np.testing.assert_allclose(p[plan.free], 6 / plan.n_free)
    assert agent.view().floor_plan is plan


def test_a_bad_map_fails_before_any_file_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vlmsearch.cli import main

    out = tmp_path / "study"
    missing = tmp_path / "nope.yaml"
    assert main(["study", "search", "--set", f"world.map={missing}", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "does not exist" in err and len(err.splitlines()) == 1
    assert not out.exists()
    rooms = _map(tmp_path)
    args = ["episode", "--set", f"world.map={rooms}", "--set", "world.start=0,0"]
    assert main([*args, "--replay", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a wall" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r.html").exists()
