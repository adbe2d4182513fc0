"""The environment API: Gymnasium conformance, determinism, no truth leaks, a user's agent."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.agent import Agent
from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.config import Preset, get_preset
from vlmsearch.env import SearchEnv
from vlmsearch.errors import ConfigError
from vlmsearch.planning import make_planner
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import MOVES, Declare, Move, decode_action, encode_action

QUICK = get_preset("quick")


def _walk(env: SearchEnv, seed: int, moves: list[int]) -> list[tuple]:
    obs, _ = env.reset(seed=seed)
    out = []
    for a in moves:
        views = tuple(
            (tuple(v["cell"]), v["image"].tobytes(), int(v["seed"])) for v in obs["views"]
        )
        out.append((tuple(obs["position"]), obs["detections"].tobytes(), views))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return out


def test_same_seed_same_trajectory() -> None:
    rng = np.random.default_rng(0)
    moves = [int(m) for m in rng.integers(0, 8, size=60)]
    env = SearchEnv(QUICK.with_overrides(world={"width": 30, "height": 30}))
    a, b = _walk(env, 7, moves), _walk(env, 7, moves)
    assert a == b
    assert _walk(env, 8, moves) != a


def test_observation_holds_no_truth_and_views_are_images() -> None:
    env = SearchEnv(QUICK)
    obs, info = env.reset(seed=3)
    assert set(obs) == {"position", "detections", "views"} and info == {"steps": 0}
    w, h = QUICK.world.shape
    assert obs["detections"].shape == (w, h) and obs["detections"].dtype == np.int8
    for _ in range(40):
        for v in obs["views"]:
            assert set(v) == {"cell", "image", "seed"}
            assert v["image"].shape == (64, 64, 3) and v["image"].dtype == np.uint8
            assert obs["detections"][v["cell"][0], v["cell"][1]] == 1  # only detections are imaged
        x, y = obs["position"]
        ok = [i for i, (dx, dy) in enumerate(MOVES) if 0 <= x + dx < w and 0 <= y + dy < h]
        obs, reward, term, _, info = env.step(ok[len(ok) // 2])
        assert reward == 0.0 and not term and set(info) == {"steps"}


def _sure_sensor(radius: int, image_radius: int | None, requery: bool = False) -> Preset:
    """QUICK, denser, with a sensor that never misses nor false-alarms, and the two ranges."""
    return QUICK.with_overrides(
        world={"n_candidates": 20},
        sensor={
            "radius": radius,
            "image_radius": image_radius,
            "p_detect": 1.0,
            "p_false_alarm": 0.0,
        },
        search={"requery_same_cell": requery},
    )


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("radius", "image_radius"), [(2, 0), (2, 1), (1, 0), (1, None)])
def test_views_come_only_from_within_the_imaging_range(
    radius: int, image_radius: int | None, requery: bool
) -> None:
    """Detections cover radius R; views only the real objects within R_img, once per cell."""
    preset = _sure_sensor(radius, image_radius, requery)
    reach = preset.sensor.imaging_radius
    env = SearchEnv(preset)
    obs, _ = env.reset(seed=2)
    objects = {c.cell for c in env.world.scenario.candidates}
    w, h = preset.world.shape
    rng = np.random.default_rng(0)
    imaged: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    n_views = 0
    for _ in range(60):
        x, y = (int(v) for v in obs["position"])
        in_view = obs["detections"] >= 0
        assert in_view.sum() == (min(x + radius, w - 1) - max(x - radius, 0) + 1) * (
            min(y + radius, h - 1) - max(y - radius, 0) + 1
        )
        cells = [(int(v["cell"][0]), int(v["cell"][1])) for v in obs["views"]]
        expected = [
            c
            for c in env.last_object_cells
            if max(abs(c[0] - x), abs(c[1] - y)) <= reach and (requery or (c, (x, y)) not in imaged)
        ]
        assert sorted(cells) == sorted(expected)
        assert {c for c in objects if max(abs(c[0] - x), abs(c[1] - y)) <= radius} == set(
            env.last_object_cells
        )
        imaged |= {(c, (x, y)) for c in cells}
        n_views += len(cells)
        ok = [i for i, (dx, dy) in enumerate(MOVES) if 0 <= x + dx < w and 0 <= y + dy < h]
        obs, *_ = env.step(ok[int(rng.integers(len(ok)))])
    assert n_views > 0


def test_the_default_imaging_range_is_the_detection_radius() -> None:
    """image_radius None and image_radius = radius give identical observations."""
    rng = np.random.default_rng(1)
    moves = [int(m) for m in rng.integers(0, 8, size=60)]
    for radius in (1, 2):
        base = QUICK.with_overrides(world={"n_candidates": 20}, sensor={"radius": radius})
        same = base.with_overrides(sensor={"image_radius": radius})
        a = _walk(SearchEnv(base), 4, moves)
        assert a == _walk(SearchEnv(same), 4, moves)
        assert any(step[2] for step in a)
        if radius > 0:
            short = base.with_overrides(sensor={"image_radius": radius - 1})
            assert _walk(SearchEnv(short), 4, moves) != a


def test_views_are_blurred_by_their_distance_from_the_robot() -> None:
    """The view log carries each view's Chebyshev distance; the camera blurs by it."""
    preset = _sure_sensor(2, None, False).with_overrides(blur={"distance_slope": 0.3})
    env = SearchEnv(preset)
    obs, _ = env.reset(seed=2)
    ref = SearchEnv(preset)
    ref.reset(seed=2)
    w, h = preset.world.shape
    rng = np.random.default_rng(0)
    seen: dict[int, int] = {}
    for _ in range(60):
        x, y = (int(v) for v in obs["position"])
        images = {(int(v["cell"][0]), int(v["cell"][1])): v["image"] for v in obs["views"]}
        for log in env.last_views:
            d = max(abs(log.cell[0] - x), abs(log.cell[1] - y))
            assert log.distance == d
            image, blur, _ = ref.world.view(log.cell, log.index, d)
            assert blur == log.blur and np.array_equal(image, images[log.cell])
            base = ref.world.view(log.cell, log.index)[1]
            assert blur == min(1.0, base + 0.3 * d)
            seen[d] = seen.get(d, 0) + 1
        ok = [i for i, (dx, dy) in enumerate(MOVES) if 0 <= x + dx < w and 0 <= y + dy < h]
        obs, *_ = env.step(ok[int(rng.integers(len(ok)))])
    assert set(seen) == {0, 1, 2}  # every distance of a radius-2 camera occurs


def test_declaration_terminates_and_says_if_correct() -> None:
    env = SearchEnv(QUICK)
    env.reset(seed=5)
    target = env.world.scenario.target.cell
    _, reward, term, trunc, info = env.step(Declare(target))
    assert term and not trunc and info["correct"] and reward == 1.0
    env.reset(seed=5)
    other = next(c.cell for c in env.world.scenario.candidates if c.cell != target)
    _, reward, term, _, info = env.step(encode_action(Declare(other), QUICK.world.shape))
    assert term and not info["correct"] and reward == -1.0
    with pytest.raises(ConfigError, match="reset"):
        env.step(0)


def test_truncation_after_t_max() -> None:
    env = SearchEnv(QUICK.with_overrides(search={"t_max": 3}))
    env.reset(seed=0)
    flags = [env.step(Move(0, 1))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_action_encoding_round_trips_and_bad_actions_are_refused() -> None:
    shape = (5, 4)
    for a in range(8 + 20):
        assert encode_action(decode_action(a, shape), shape) == a
    assert decode_action(0, shape) == Move(*MOVES[0])
    assert decode_action(8 + 2 * 5 + 3, shape) == Declare((3, 2))
    for bad in (-1, 28, 1.5, "north", True):
        with pytest.raises(ConfigError):
            decode_action(bad, shape)
    env = SearchEnv(QUICK)
    env.reset(seed=0, options=None)
    with pytest.raises(ConfigError):
        env.step(Move(2, 0))
    with pytest.raises(ConfigError, match="no move is feasible"):
        env.step(Move(0, 0))
    with pytest.raises(ConfigError):
        env.reset(seed=0, options={"difficulty": 3})
    with pytest.raises(ConfigError):
        SearchEnv(QUICK, render_mode="human")


def test_render_draws_the_map() -> None:
    env = SearchEnv(QUICK, render_mode="rgb_array")
    env.reset(seed=1)
    img = env.render()
    assert img is not None and img.shape == (12 * 16, 12 * 16, 3) and img.dtype == np.uint8
    assert SearchEnv(QUICK).render() is None


def test_our_agent_runs_on_the_env_api() -> None:
    """The README's example: a user's loop with our agent (or their own) over `SearchEnv`."""
    env = SearchEnv(QUICK)
    obs, info = env.reset(seed=3)
    task = env.task
    agent = Agent(
        task,
        make_planner("eig", alpha=0.5, beta=0.5),
        sensor=QUICK.sensor,
        search=QUICK.search,
        observation_model=default_observation_model(task.vocabulary, 0),
        perception=Perception(
            EmbeddedVLM(), get_interface("direct-score"), attribute_queries(task.vocabulary)
        ),
    )
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
    assert terminated and "correct" in info
    assert agent.stats.vlm_queries > 0


def test_gymnasium_check_env_passes() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import vlmsearch.env  # noqa: F401 - registers the id

    env = gymnasium.make("vlmsearch/TargetSearch-v0", preset="quick", render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    frame = env.render()
    assert frame.shape[2] == 3
    obs2, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs2)
    env.close()
    # the module:id form imports the package itself
    gymnasium.make("vlmsearch.env:vlmsearch/TargetSearch-v0").close()


def test_the_documented_ten_line_agent_runs() -> None:
    """docs/environment.md's 'own agent' example is executed as written."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "environment.md").read_text()
    block = text.split("## Your own agent in ten lines", 1)[1].split("```python", 1)[1]
    code = block.split("```", 1)[0]
    scope: dict[str, object] = {}
    exec(compile(code, "environment.md", "exec"), scope)
    assert scope["done"] is True and scope["reward"] in (1.0, -1.0, 0.0)
