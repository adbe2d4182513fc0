"""The environments on a floor plan: the known map in the observation, walls in the picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlmsearch.cli import main
from vlmsearch.config import Preset, get_preset

#: Four rooms around an open hall; the start (nearest the centre) has eight free neighbours.
HALL = """\
################
#..#........#..#
#..#........#..#
#..............#
#..#........#..#
#..#........#..#
####........####
#..#........#..#
#..#.........#.#
#..............#
#..#........#..#
################
"""


@pytest.fixture
def hall(tmp_path: Path) -> Preset:
    path = tmp_path / "hall.txt"
    path.write_text(HALL, encoding="utf-8")
    return get_preset("quick").with_overrides(world={"map": str(path)})


def test_gym_env_on_a_map_exposes_the_known_map_and_passes_check_env(hall: Preset) -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import vlmsearch.env  # noqa: F401 - registers the id
    from vlmsearch.env.render import WALL_RGB
    from vlmsearch.world.layout import world_layout

    plan = world_layout(hall).plan
    env = gymnasium.make("vlmsearch/TargetSearch-v0", preset=hall, render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=2)
    assert env.observation_space["free_map"].shape == plan.shape == (16, 12)
    assert np.array_equal(obs["free_map"], plan.free.astype(np.int8))
    assert env.observation_space.contains(obs)
    assert env.action_space.n == 8 + 16 * 12
    frame = env.render()  # the map's image: row 0 is y = H - 1
    c, h = 16, plan.shape[1]
    for x, y in np.argwhere(~plan.free):
        assert tuple(frame[(h - 1 - y) * c + c // 2, x * c + c // 2]) == WALL_RGB
    for x, y in np.argwhere(plan.free):
        assert tuple(frame[(h - 1 - y) * c + 4, x * c + 4]) != WALL_RGB
    env.close()


def test_open_grid_observation_has_no_free_map() -> None:
    pytest.importorskip("gymnasium")
    from vlmsearch.env.gym import TargetSearchEnv

    env = TargetSearchEnv("quick")
    obs, _ = env.reset(seed=0)
    assert "free_map" not in obs and "free_map" not in env.observation_space.spaces


def test_team_envs_on_a_map_pass_the_api_tests(hall: Preset) -> None:
    gymnasium = pytest.importorskip("gymnasium")
    pytest.importorskip("pettingzoo")
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    import vlmsearch.env  # noqa: F401
    from vlmsearch.env.team import TeamSearchEnv

    team = hall.with_overrides(team={"robots": 2})
    env = TeamSearchEnv(team)
    parallel_api_test(env, num_cycles=60)
    obs, _ = env.reset(seed=1)
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert obs[a]["free_map"].sum() == env.world.floor_plan.n_free
    joint = gymnasium.make("vlmsearch/TeamSearch-v0", preset=hall, robots=2)
    check_env(joint.unwrapped, skip_render_check=True)


def test_demo_on_a_map_draws_the_walls(hall: Preset, tmp_path: Path) -> None:
    from PIL import Image

    assert hall.world.map is not None
    out = tmp_path / "demo"
    assert main(["demo", "--preset", "quick", "--set", f"world.map={hall.world.map}",
                 "--out", str(out)]) == 0  # fmt: skip
    img = np.asarray(Image.open(out / "map.png").convert("RGB"))
    assert img.shape == (12 * 16, 16 * 16, 3)
    from vlmsearch.env.render import WALL_RGB

    assert tuple(img[8, 8]) == WALL_RGB  # the top-left corner is a wall
    assert main(["demo", "--out", str(tmp_path / "open")]) == 0
    assert not (tmp_path / "open" / "map.png").exists()  # the open grid: as before


def test_gym_moves_into_walls_are_no_ops_and_say_so(hall: Preset) -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import vlmsearch.env  # noqa: F401 - registers the id
    from vlmsearch.world.actions import MOVES

    # start next to a wall: (1, 1) has walls left and below
    preset = hall.with_overrides(world={"start": (1, 1)})
    env = gymnasium.make("vlmsearch/TargetSearch-v0", preset=preset)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    obs, _, term, trunc, info = env.step(MOVES.index((-1, 0)))
    assert info["blocked"] and tuple(obs["position"]) == (1, 1) and info["steps"] == 1
    obs, _, _, _, info = env.step(MOVES.index((0, 1)))
    assert not info["blocked"] and tuple(obs["position"]) == (1, 2)
    # random actions never raise: a learner's bumps are no-ops
    for a in np.random.default_rng(0).integers(0, 8, 60):
        obs, _, term, trunc, info = env.step(int(a))
        assert env.unwrapped.core.world.floor_plan.is_free(tuple(obs["position"]))
        if term or trunc:
            break
    env.close()


def test_the_library_env_still_refuses_a_move_into_a_wall(hall: Preset) -> None:
    from vlmsearch.env.core import SearchEnv
    from vlmsearch.errors import ConfigError
    from vlmsearch.world.actions import Move

    env = SearchEnv(hall.with_overrides(world={"start": (1, 1)}), seed=0)
    env.reset()
    with pytest.raises(ConfigError, match="into a wall"):
        env.step(Move(-1, 0))
    with pytest.raises(ConfigError, match="blocked_moves"):
        SearchEnv(hall, blocked_moves="bounce")
