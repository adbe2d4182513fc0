"""Contract tests over every registered planner, and the behaviour of each."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.config import SensorConfig
from vlmsearch.errors import ConfigError
from vlmsearch.planning import (
    MOVE_OFFSETS,
    PLANNERS,
    AgentView,
    EIGPlanner,
    lawnmower_waypoints,
    make_planner,
    planner_names,
)
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.sensor import footprint_cells

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)
DEFAULT_PARAMS = {
    "eig": {"alpha": 0.5, "beta": 0.5, "horizon": 3},
    "pouct": {"num_sims": 30},  # a fixed number of simulations: reproducible and quick
}
#: Planners that need an optional extra: the contract is checked where it is installed.
EXTRAS = {"pouct": "pomdp_py"}


def build(name: str):  # type: ignore[no-untyped-def]
    if name in EXTRAS:
        pytest.importorskip(EXTRAS[name])
    return make_planner(name, **DEFAULT_PARAMS.get(name, {}))


def fresh_view(model, shape, position, *, n_total=3, requery=False):  # type: ignore[no-untyped-def]
    sensor = SensorConfig()
    return AgentView(
        position=position,
        shape=shape,
        step=0,
        spatial=SpatialBelief(shape, min(n_total, shape[0] * shape[1]), 0.9, 0.02),
        semantic=SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight),
        queried_from={},
        sensor=sensor,
        observation_model=model,
        horizon=3,
        requery_same_cell=requery,
    )


def test_registry() -> None:
    assert {"eig", "random", "coverage"} <= set(planner_names())
    assert isinstance(make_planner("eig", alpha=1.0, beta=0.0), EIGPlanner)
    with pytest.raises(ConfigError, match="unknown planner"):
        make_planner("nope")
    with pytest.raises(ConfigError, match="no parameter"):
        make_planner("random", alpha=1.0)
    for bad in ({"alpha": -1.0}, {"alpha": 0.0, "beta": 0.0}, {"spatial": "x"}, {"horizon": 9}):
        with pytest.raises(ConfigError):
            make_planner("eig", **bad)


def test_agent_view_holds_no_world_types() -> None:
    """A planner's only input carries beliefs and models, never scenario objects."""
    names = {f.name for f in dataclasses.fields(AgentView)}
    assert names == {
        "position",
        "shape",
        "step",
        "spatial",
        "semantic",
        "queried_from",
        "sensor",
        "observation_model",
        "horizon",
        "requery_same_cell",
        "blur",  # the agent's camera model (blur range, distance slope), not the world's
        "query_policy",  # which views the agent asks its VLM about (its own choice)
        "floor_plan",  # the known map (free cells, motion rule): known to the agent (§9)
    }
    text = " ".join(str(f.type) for f in dataclasses.fields(AgentView))
    assert "Scenario" not in text and "Candidate" not in text


@pytest.mark.parametrize("name", sorted(PLANNERS))
@pytest.mark.parametrize(
    ("shape", "start"), [((20, 20), (10, 10)), ((6, 5), (0, 0)), ((1, 7), (0, 3)), ((2, 2), (1, 1))]
)
def test_contract_feasible_moves(obs_model, name, shape, start) -> None:  # type: ignore[no-untyped-def]
    """Every planner returns an 8-connected move that stays on the grid, step after step."""
    planner = build(name)
    planner.reset()
    view = fresh_view(obs_model, shape, start)
    rng = np.random.default_rng(0)
    pos = start
    moves = {tuple(m) for m in MOVE_OFFSETS.tolist()}
    for step in range(12):
        view = dataclasses.replace(view, position=pos, step=step)
        result = planner.plan(view, rng)
        assert result.move in moves
        pos = (pos[0] + result.move[0], pos[1] + result.move[1])
        assert 0 <= pos[0] < shape[0] and 0 <= pos[1] < shape[1]
        cells = footprint_cells(pos, shape, 1)
        view.spatial.update(cells, np.zeros(len(cells), dtype=bool))
        if result.path:
            assert result.path[0] == pos
            assert all(0 <= x < shape[0] and 0 <= y < shape[1] for x, y in result.path)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_contract_no_move_on_single_cell(obs_model, name) -> None:  # type: ignore[no-untyped-def]
    planner = build(name)
    view = fresh_view(obs_model, (1, 1), (0, 0), n_total=1)
    assert planner.plan(view, np.random.default_rng(0)).move == (0, 0)


def test_eig_is_deterministic_and_breaks_ties_by_order(obs_model) -> None:  # type: ignore[no-untyped-def]
    view = fresh_view(obs_model, (20, 20), (10, 10))
    a = EIGPlanner(alpha=1.0, beta=0.0, horizon=3).plan(view, np.random.default_rng(1))
    b = EIGPlanner(alpha=1.0, beta=0.0, horizon=3).plan(view, np.random.default_rng(2))
    assert a.move == b.move and a.path == b.path
    # uniform belief in the interior: many exact ties; the winner is the first of them
    scores = EIGPlanner(alpha=1.0, beta=0.0, horizon=3).score_paths(view, np.random.default_rng(0))
    best = scores.best()
    assert best == int(np.flatnonzero(scores.score == scores.score[scores.feasible].max())[0])


def test_eig_plan_reports_components(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = make_view(obs_model, 11)
    res = EIGPlanner(alpha=0.3, beta=0.7).plan(view, np.random.default_rng(0))
    assert len(res.path) == 5
    assert res.info["score"] == pytest.approx(0.3 * res.info["I_sp"] + 0.7 * res.info["I_sem"])
    assert res.info["I_sp"] > 0 and res.info["I_sem"] > 0


def test_eig_goes_for_information(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Explored all around except one side: spatial EIG heads for the unexplored side."""
    view = fresh_view(obs_model, (20, 20), (10, 10), n_total=10)
    p = np.full((20, 20), 0.025)
    p[:, :] = 1e-4
    p[15:, :] = 0.025  # only x >= 15 is unexplored
    view = dataclasses.replace(
        view, spatial=SpatialBelief((20, 20), 10, 0.9, 0.02, prior=p), horizon=5
    )
    res = EIGPlanner(alpha=1.0, beta=0.0).plan(view, np.random.default_rng(0))
    assert res.move[0] == 1
    sem_only = EIGPlanner(alpha=0.0, beta=1.0).plan(view, np.random.default_rng(0))
    assert sem_only.move[0] == 1  # discovery value follows the occupancy belief too


def test_semantic_eig_does_not_value_used_viewpoints(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Pure identity beside a candidate queried from every cell around it must move away."""
    shape = (20, 20)
    view = fresh_view(obs_model, shape, (10, 10), n_total=10)
    sem = view.semantic
    sem.update((10, 11), {f.name: np.full(3, 1 / 3) for f in PAPER_VOCABULARY}, 0.9)
    ring = frozenset((10 + dx, 11 + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))
    p = np.full(shape, 1e-6)
    p[0:3, :] = 0.025  # something to discover, far away on the left
    view = dataclasses.replace(
        view,
        spatial=SpatialBelief(shape, 10, 0.9, 0.02, prior=p),
        queried_from={(10, 11): ring},
        horizon=5,
    )
    res = EIGPlanner(alpha=0.0, beta=1.0).plan(view, np.random.default_rng(0))
    assert res.info["I_sem"] < 1e-3  # nothing reachable in 5 steps
    free = dataclasses.replace(view, queried_from={})
    res_free = EIGPlanner(alpha=0.0, beta=1.0).plan(free, np.random.default_rng(0))
    assert res_free.info["I_sem"] > 0.01


def test_lawnmower_covers_grid() -> None:
    for shape, spacing in (((20, 20), 3), ((7, 4), 3), ((1, 5), 3), ((10, 10), 5)):
        pts = lawnmower_waypoints(shape, spacing)
        half = spacing // 2
        seen = np.zeros(shape, dtype=bool)
        for (x0, y0), (x1, y1) in itertools.pairwise(pts):
            for x in range(min(x0, x1), max(x0, x1) + 1):
                for y in range(min(y0, y1), max(y0, y1) + 1):
                    seen[max(x - half, 0) : x + half + 1, max(y - half, 0) : y + half + 1] = True
        assert seen.all(), shape


def test_coverage_sweeps_everything_then_restarts(obs_model) -> None:  # type: ignore[no-untyped-def]
    shape = (20, 20)
    planner = make_planner("coverage")
    view = fresh_view(obs_model, shape, (10, 10))
    pos = (10, 10)
    seen = np.zeros(shape, dtype=bool)
    first_full = None
    for step in range(600):
        cells = footprint_cells(pos, shape, 1)
        seen[cells[:, 0], cells[:, 1]] = True
        if seen.all() and first_full is None:
            first_full = step
            seen[:] = False
            seen[cells[:, 0], cells[:, 1]] = True
        elif first_full is not None and seen.all():
            break
        move = planner.plan(dataclasses.replace(view, position=pos), np.random.default_rng(0)).move
        pos = (pos[0] + move[0], pos[1] + move[1])
    assert first_full is not None and first_full < 200
    assert seen.all()  # a second full sweep after restarting
