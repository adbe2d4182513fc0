"""One episode end to end: determinism, paired streams, world/agent separation, failures, trace."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import vlmsearch.agent as agent_module
from vlmsearch.agent import Agent
from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.config import get_preset
from vlmsearch.env import SearchEnv
from vlmsearch.episode import EpisodeResult, run_episode, write_trace
from vlmsearch.errors import ConfigError
from vlmsearch.planning import EIGPlanner, make_planner
from vlmsearch.planning.paths import move_sequences
from vlmsearch.vlm.base import Capabilities, Choice, VLMRequest, VLMResponse, attribute_queries
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import MOVES, Move
from vlmsearch.world.scenario import Candidate, Scenario
from vlmsearch.world.simulator import World

QUICK = get_preset("quick")
PAPER = get_preset("paper")
TIMING = {"plan_ms", "plan_ms_median", "plan_ms_max", "plan_ms_total"}


def _strip_timing(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_timing(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_strip_timing(v) for v in obj]
    return obj


def test_result_fields_and_json() -> None:
    res = run_episode(QUICK, "eig", {"alpha": 0.5, "beta": 0.5}, 0, record_trace=True)
    assert isinstance(res, EpisodeResult)
    d = res.to_dict()
    for key in (
        "converged",
        "correct",
        "steps",
        "declared_id",
        "target_id",
        "candidates_discovered",
        "target_seen",
        "vlm_queries",
        "failed_queries",
        "plan_ms_median",
        "plan_ms_max",
    ):
        assert key in d
    json.dumps(d)
    json.dumps(res.to_dict(include_trace=True))
    assert res.trace is not None and len(res.trace) == res.steps + 1
    assert res.vlm_queries == sum(len(t.queries) for t in res.trace)
    if res.converged:
        assert res.trace[-1].posterior.candidates
        assert res.trace[-1].posterior.max_pi >= 0.95
    assert res.correct == (res.converged and res.declared_id == res.target_id)
    first = res.trace[0]
    assert first.path is not None and first.I_sp is not None and first.move
    assert res.trace[1].position == (
        first.position[0] + first.move[0],
        first.position[1] + first.move[1],
    )
    assert res.trace[-1].path is None


def test_same_seed_same_episode_and_trace() -> None:
    a = run_episode(PAPER, "eig", {"alpha": 0.5, "beta": 0.5}, 5, record_trace=True)
    b = run_episode(PAPER, "eig", {"alpha": 0.5, "beta": 0.5}, 5, record_trace=True)
    assert _strip_timing(a.to_dict(include_trace=True)) == _strip_timing(
        b.to_dict(include_trace=True)
    )
    c = run_episode(PAPER, "random", {}, 5)
    d = run_episode(PAPER, "random", {}, 5)
    assert _strip_timing(c.to_dict()) == _strip_timing(d.to_dict())


def test_conditions_share_environment_and_blur_draws() -> None:
    # without distance blur a view's blur depends on (seed, cell, view index) only
    wide = get_preset("wide-view")
    runs = [
        run_episode(wide, name, params, 3, record_trace=True)
        for name, params in (("random", {}), ("eig", {"alpha": 1.0, "beta": 0.0}))
    ]
    assert runs[0].header and runs[1].header
    assert runs[0].header.scenario == runs[1].header.scenario
    draws = []
    for r in runs:
        assert r.trace is not None
        draws.append({(q.cell, q.query_index): q.blur for step in r.trace for q in step.queries})
    common = set(draws[0]) & set(draws[1])
    assert common, "both conditions should query some candidate"
    assert all(draws[0][k] == draws[1][k] for k in common)


def test_world_streams_are_independent_of_the_path() -> None:
    w1, w2 = World(PAPER, 9), World(PAPER, 9)
    cell = w1.scenario.candidates[0].cell
    w2.sense((0, 0))  # a different sensor history does not move the camera stream
    img1, blur1, seed1, _ = w1.camera(cell)
    img2, blur2, seed2, _ = w2.camera(cell)
    assert blur1 == blur2 and seed1 == seed2 and np.array_equal(img1, img2)
    _, blur3, _, index = w1.camera(cell)
    assert index == 1 and blur3 != blur1


def _reachable(root: object, limit: int = 200_000) -> list[object]:
    """Objects reachable from `root` through instance state and containers (not code)."""
    skip = (type, type(len), type(_reachable), type(np), str, bytes, int, float)
    seen: set[int] = set()
    stack = [root]
    out = []
    while stack and len(seen) < limit:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, skip):
            continue
        seen.add(id(obj))
        out.append(obj)
        if isinstance(obj, dict):
            stack.extend(obj.keys())
            stack.extend(obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset)):
            stack.extend(obj)
        elif isinstance(obj, np.ndarray):
            if obj.dtype == object:
                stack.extend(obj.ravel().tolist())
        else:
            if hasattr(obj, "__dict__"):
                stack.extend(vars(obj).values())
            for slot in getattr(type(obj), "__slots__", ()):
                if hasattr(obj, slot):
                    stack.append(getattr(obj, slot))
            if dataclasses.is_dataclass(obj):
                stack.extend(getattr(obj, f.name) for f in dataclasses.fields(obj))
            if hasattr(obj, "__self__"):  # bound methods (e.g. a reliability callable)
                stack.append(obj.__self__)
    return out


def test_agent_cannot_reach_the_scenario(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run a real episode, capture the agent, and search its whole object graph."""
    captured: list[Agent] = []
    original = Agent.__init__

    def spy(self: Agent, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        captured.append(self)

    monkeypatch.setattr(Agent, "__init__", spy)
    res = run_episode(PAPER, "eig", {"alpha": 0.5, "beta": 0.5}, 2)
    assert res.vlm_queries > 0 and len(captured) == 1
    objs = _reachable(captured[0])
    assert len(objs) > 50
    assert not [o for o in objs if isinstance(o, (Scenario, Candidate, World))]


def test_agent_module_never_imports_world_truth() -> None:
    tree = ast.parse(Path(agent_module.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
            imported.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    assert not any("scenario" in m or "render" in m for m in imported), imported
    assert "vlmsearch.world" not in imported  # the package re-exports Scenario
    assert not hasattr(agent_module, "Scenario") and not hasattr(agent_module, "Candidate")


class GarbageBackend:
    """A backend whose every answer is malformed."""

    name = "garbage"
    model = "garbage-1"
    capabilities = Capabilities(logprobs=False, n=False, json_schema=True)

    def complete(self, request: VLMRequest) -> VLMResponse:
        return VLMResponse(choices=(Choice(text="the object looks nice"),), model=self.model)


def test_failed_answers_are_counted_and_fuse_nothing() -> None:
    res = run_episode(QUICK, "coverage", {}, 0, backend=GarbageBackend(), record_trace=True)
    assert res.vlm_queries > 0
    assert res.failed_queries == res.vlm_queries
    assert res.candidates_discovered == 0 and not res.converged and res.steps == QUICK.search.t_max
    assert res.declared_id is None and not res.correct
    assert res.trace is not None
    errors = [q.error for t in res.trace for q in t.queries]
    assert all(errors)


TWO_RANGES = [(1, None), (2, 0), (2, 1), (1, 0)]  # (detection radius, image_radius)


def _chebyshev(a: tuple[int, int], b: tuple[int, int]) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


@pytest.mark.parametrize(("radius", "image_radius"), TWO_RANGES)
def test_no_requery_from_the_same_cell(radius: int, image_radius: int | None) -> None:
    # the camera's rule under the paper's query policy (a threshold policy may ask about a
    # kept view at a later step, from elsewhere: `test_query_policies`)
    preset = PAPER.with_overrides(
        sensor={"radius": radius, "image_radius": image_radius}, search={"query_policy": "every"}
    )
    reach = preset.sensor.imaging_radius
    res = run_episode(preset, "eig", {"alpha": 0.0, "beta": 1.0}, 4, record_trace=True)
    assert res.trace is not None
    used = set()
    for step in res.trace:
        for q in step.queries:
            key = (q.cell, step.position)
            assert key not in used
            assert _chebyshev(q.cell, step.position) <= reach  # the camera's range
            used.add(key)
    assert used


def test_trace_file_round_trip(tmp_path: Path) -> None:
    res = run_episode(QUICK, "random", {}, 2, record_trace=True)
    path = write_trace(res, tmp_path / "t" / "trace.jsonl")
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines[0]["type"] == "header" and lines[0]["result"]["steps"] == res.steps
    assert lines[0]["scenario"]["target_id"] == res.target_id
    assert [x["type"] for x in lines[1:]] == ["step"] * (res.steps + 1)
    with pytest.raises(ConfigError):
        write_trace(run_episode(QUICK, "random", {}, 2), tmp_path / "x.jsonl")


def test_bad_inputs() -> None:
    with pytest.raises(ConfigError):
        run_episode(QUICK, "nope", {}, 0)
    with pytest.raises(ConfigError):
        run_episode(QUICK, "eig", {"gamma": 1}, 0)
    with pytest.raises(ConfigError):
        run_episode(QUICK, "random", {}, -1)


@pytest.mark.parametrize(
    "interface",
    [
        "direct-score",
        "direct-probability",
        "token-logprob",
        "sampling",
        "verbal-top1",
        "verbal-topk",
    ],
)
def test_every_interface_runs(interface: str) -> None:
    res = run_episode(QUICK, "coverage", {}, 4, interface=interface)
    assert res.interface == interface
    assert res.vlm_queries > 0 and res.failed_queries == 0


@pytest.mark.parametrize(("radius", "image_radius"), TWO_RANGES)
def test_requery_policy_follows_the_preset(radius: int, image_radius: int | None) -> None:
    preset = PAPER.with_overrides(
        sensor={"radius": radius, "image_radius": image_radius},
        search={"requery_same_cell": True, "query_policy": "every"},
    )
    reach = preset.sensor.imaging_radius
    res = run_episode(preset, "eig", {"alpha": 0.0, "beta": 1.0}, 4, record_trace=True)
    assert res.trace is not None
    pairs = [(q.cell, step.position) for step in res.trace for q in step.queries]
    assert all(_chebyshev(c, pos) <= reach for c, pos in pairs)
    # every detection within the camera's range is queried: one to one
    in_range = [
        c for step in res.trace for c in step.object_cells if _chebyshev(c, step.position) <= reach
    ]
    assert len(pairs) == len(in_range) > 0


@pytest.mark.parametrize("policy", ["every", "selective:tau=0.03", "budget:k=1"])
@pytest.mark.parametrize("slope", [0.0, 0.6])
@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("radius", "image_radius"), TWO_RANGES)
def test_planned_query_opportunities_are_the_views_delivered(
    radius: int, image_radius: int | None, requery: bool, slope: float, policy: str
) -> None:
    """The planner's opportunity counts for a path equal the views the env delivers along it.

    A sensor that never misses (p_d = 1, p_fa = 0) turns every opportunity into a view. Mid-
    episode, the EIG planner's `PathScores.opportunities` of a random feasible 5-step path
    is compared, per real object, with the views the env then delivers walking that path.
    Objects whose only answers failed to parse are skipped: the planner treats their cell
    as a possible discovery with no used viewpoints, a documented simplification. With blur
    that grows with distance the (near, far) split (`opportunities_by_distance`) is compared
    with the delivered views' distances (0, or >= 1) too. Under every query policy: a view
    the policy skipped still uses its viewpoint (the camera will not repeat it), and the
    agent's record of used viewpoints, which the planner reads, must say so.
    """
    preset = PAPER.with_overrides(
        world={"n_candidates": 25},
        sensor={
            "radius": radius,
            "image_radius": image_radius,
            "p_detect": 1.0,
            "p_false_alarm": 0.0,
        },
        search={"requery_same_cell": requery, "query_policy": policy},
        blur={"distance_slope": slope},
    )
    reach, h = preset.sensor.imaging_radius, 5
    checked = 0
    for seed in range(3):
        env = SearchEnv(preset)
        obs, _ = env.reset(seed=seed)
        agent = Agent(
            env.task,
            make_planner("eig", alpha=0.0, beta=1.0, horizon=h),
            sensor=preset.sensor,
            search=preset.search,
            observation_model=default_observation_model(env.task.vocabulary, 0),
            perception=Perception(
                EmbeddedVLM(),
                get_interface("direct-score"),
                attribute_queries(env.task.vocabulary),
            ),
            blur=preset.blur,
        )
        rng = np.random.default_rng(seed)
        w, hh = preset.world.shape
        history = []
        for _ in range(6):  # some history: known candidates, used viewpoints
            agent.observe(obs)
            x, y = agent.position
            ok = [Move(*m) for m in MOVES if 0 <= x + m[0] < w and 0 <= y + m[1] < hh]
            history.append(ok[int(rng.integers(len(ok)))])
            obs, *_ = env.step(history[-1])
        agent.observe(obs)
        view = agent.view()
        assert view.query_policy.spec == policy
        scores = EIGPlanner(alpha=0.0, beta=1.0, horizon=h).score_paths(view, rng)
        assert scores.by_distance == (slope > 0 and reach > 0)
        offsets, _ = move_sequences(h)
        for index in rng.choice(np.nonzero(scores.feasible)[0], 4, replace=False):
            known, new = scores.opportunities(int(index))
            split_known, split_new = (
                scores.opportunities_by_distance(int(index)) if scores.by_distance else ({}, {})
            )
            near: dict[tuple[int, int], int] = {}
            env_copy = SearchEnv(preset)  # replay the history, then walk this path
            env_copy.reset(seed=seed)
            for move in history:
                env_copy.step(move)
            delivered: dict[tuple[int, int], int] = {}
            prev = view.position
            for dx, dy in offsets[index]:
                cell = (int(view.position[0] + dx), int(view.position[1] + dy))
                obs2, *_ = env_copy.step(Move(cell[0] - prev[0], cell[1] - prev[1]))
                prev = cell
                for v in obs2["views"]:
                    c = (int(v["cell"][0]), int(v["cell"][1]))
                    delivered[c] = delivered.get(c, 0) + 1
                for log in env_copy.last_views:
                    assert log.distance == _chebyshev(log.cell, cell)
                    near[log.cell] = near.get(log.cell, 0) + (log.distance == 0)
            for cand in env.world.scenario.candidates:
                c = cand.cell
                if c in agent.semantic:
                    far = _chebyshev(c, view.position) > h + reach
                    if not far and c not in known:  # the policy spends no look on it
                        assert policy.startswith("selective"), (seed, c)
                        looks = [(c, 0), (c, 1)]
                        assert np.all(agent.look_gains(looks) < 0.03 + 0.01), (seed, c)
                        continue
                    predicted = 0 if far else known[c]
                elif c in agent.queried_from:
                    continue  # only failed answers so far (see the docstring)
                else:
                    predicted = new.get(c, 0)
                assert predicted == delivered.get(c, 0), (seed, int(index), c)
                checked += predicted
                if scores.by_distance and predicted:
                    got = split_known[c] if c in agent.semantic else split_new[c]
                    n = near.get(c, 0)
                    assert got == (n, delivered[c] - n), (seed, int(index), c)
    assert checked > 0


# -- stepping an episode from a script (start_episode / drive_episode, look_from) -----------


@pytest.mark.parametrize(("planner", "seed"), [("eig", 1), ("eig-global", 2), ("frontier", 3)])
def test_start_and_drive_episode_is_run_episode(planner: str, seed: int) -> None:
    from vlmsearch.episode import drive_episode, start_episode

    res = run_episode(QUICK, planner, {}, seed)
    env, obs, team = start_episode(QUICK, planner, {}, seed)
    drive_episode(env, obs, team)
    brain = team.brain_of(0)
    assert team.steps == res.steps
    assert team.vlm_queries == res.vlm_queries
    assert team.declaration() == (res.declared_cell, res.declared_probability)
    assert brain.semantic.n_discovered == res.candidates_discovered


def test_look_from_is_an_oracle_look_that_the_belief_fuses() -> None:
    from vlmsearch.env.team import robot_name
    from vlmsearch.episode import start_episode

    preset = QUICK.with_overrides(search={"t_max": 3})
    env, _, team = start_episode(preset, "eig", {}, 0)
    target = env.world.scenario.target.cell
    brain = team.brain_of(0)
    before = team.vlm_queries
    for _ in range(20):  # the sensor detects with p_d < 1: look until the camera images it
        o = env.look_from(0, target)
        assert tuple(o["position"]) == target and env.positions[0] == target
        team.observe({robot_name(0): o})
        if target in brain.queried_from.get(target, frozenset()):
            break
    assert target in brain.queried_from[target]
    assert team.vlm_queries > before and env.steps == 0  # a look, not a move
    with pytest.raises(ConfigError, match="not a free cell"):
        env.look_from(0, (-1, 0))
    with pytest.raises(ConfigError, match="unknown robot"):
        env.look_from(1, target)
