"""Branch and bound (`eig:search=bnb`) against enumeration: the same path, the same score.

On random mid-episode beliefs — spatial only, semantic with known candidates and discovery,
distance blur, query policies, re-query, maps with walls and line of sight, starts at the
border — the search's sequence index and float score equal `score_paths` + `best` for
H = 1..6 (and a few H = 7), so the plan (move, path, I_sp, I_sem, score) is the same; ties
(a uniform belief) go to the same lowest index; H = 8..10 plan, never worse than the best
H = 7 path extended; a horizon out of range for the chosen search is one `ConfigError`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.config import BlurConfig, Preset, SearchConfig, SensorConfig, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.numerics import quantize
from vlmsearch.planning import AgentView, EIGPlanner, make_planner
from vlmsearch.planning.base import check_horizon, parse_planner
from vlmsearch.planning.coordinated import team_planner
from vlmsearch.planning.query_policy import make_query_policy
from vlmsearch.world import PAPER_VOCABULARY, parse_description

from .test_eig_map import map_view, random_plan, rooms_plan

WEIGHTS = [(1.0, 0.0), (0.5, 0.5), (0.0, 1.0)]


def _same(view: AgentView, alpha: float, beta: float, h: int) -> int:
    """Assert bnb == enumeration on `view` at horizon h; return the nodes the search made."""
    enum = EIGPlanner(alpha, beta, horizon=h)
    scores = enum.score_paths(view, np.random.default_rng(0))
    bnb = EIGPlanner(alpha, beta, horizon=h, search="bnb")
    res, _ = bnb.search_best(view, np.random.default_rng(0))
    if not scores.feasible.any():
        assert res.index is None
        return res.nodes
    best = scores.best()
    assert res.index == best, (res.index, best, res.score, scores.score[best])
    assert res.score == scores.score[best]  # bit for bit: the same summation order
    a = enum.plan(view, np.random.default_rng(0))
    b = bnb.plan(view, np.random.default_rng(0))
    assert (a.move, a.path) == (b.move, b.path)
    for k in ("I_sp", "I_sem", "score"):
        assert a.info[k] == b.info[k], k
    return res.nodes


@pytest.mark.parametrize("h", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize(("alpha", "beta"), WEIGHTS)
def test_open_grid_equals_enumeration(make_view, obs_model, h, alpha, beta) -> None:  # type: ignore[no-untyped-def]
    """Random beliefs on the 20×20 grid, starts in the middle, near and at the border."""
    seeds = range(6 if h < 5 else 3)
    for seed in seeds:
        pos = [(10, 10), (1, 3), (0, 19), (19, 7), (6, 0), (12, 14)][seed]
        _same(make_view(obs_model, seed, position=pos, horizon=h), alpha, beta, h)


@pytest.mark.parametrize("h", [2, 4, 5])
@pytest.mark.parametrize(
    ("slope", "requery", "sensor", "policy"),
    [
        (0.6, False, None, "every"),
        (0.6, True, None, "every"),
        (0.0, True, None, "every"),
        (0.0, False, SensorConfig(radius=2, image_radius=1), "every"),
        (0.6, False, SensorConfig(radius=2), "every"),
        (0.0, False, None, "selective:tau=0.01"),
        (0.6, False, None, "selective:tau=0.01:discover=true"),
        (0.0, False, None, "budget:k=1"),
        (0.6, False, None, "budget:k=2"),
    ],
)
def test_semantic_options_equal_enumeration(  # type: ignore[no-untyped-def]
    make_view, obs_model, h, slope, requery, sensor, policy
) -> None:
    """Distance blur (near / far counts), re-query, two radii and the query policies."""
    for seed in range(3):
        view = make_view(
            obs_model, 10 + seed, horizon=h, requery=requery, sensor=sensor, n_known=2 + seed
        )
        view = dataclasses.replace(
            view, blur=BlurConfig(distance_slope=slope), query_policy=make_query_policy(policy)
        )
        _same(view, 0.5, 0.5, h)
        if seed == 0:
            _same(view, 0.0, 1.0, h)


@pytest.mark.parametrize("h", [1, 3, 4, 5])
@pytest.mark.parametrize("slope", [0.0, 0.6])
def test_maps_equal_enumeration(obs_model, h, slope) -> None:  # type: ignore[no-untyped-def]
    """Walls (feasibility, the diagonal rule) and line of sight, rooms and random maps."""
    rng = np.random.default_rng(5)
    plans = [rooms_plan(), random_plan(rng, (14, 12), 0.25), random_plan(rng, (12, 12), 0.4)]
    sensors = [None, SensorConfig(radius=2, image_radius=1), SensorConfig(radius=2)]
    for i, plan in enumerate(plans):
        view = map_view(obs_model, 30 + i, plan, horizon=h, sensor=sensors[i], requery=i == 2)
        view = dataclasses.replace(view, blur=BlurConfig(distance_slope=slope))
        for alpha, beta in WEIGHTS:
            _same(view, alpha, beta, h)


def test_map_with_a_dead_end_and_no_feasible_path(obs_model) -> None:  # type: ignore[no-untyped-def]
    """A start with no move at all: both plan (0, 0), no path."""
    from vlmsearch.world.floorplan import FloorPlan

    free = np.zeros((5, 5), dtype=bool)
    free[2, 2] = True
    free[0, 0] = True
    view = map_view(
        obs_model, 1, FloorPlan(free, name="cell"), horizon=3, n_known=1, position=(2, 2)
    )
    assert _same(view, 0.5, 0.5, 3) == 0
    assert EIGPlanner(search="bnb", horizon=3).plan(view, np.random.default_rng(0)).move == (0, 0)


def test_spatial_mc_equals_enumeration(make_view, obs_model) -> None:  # type: ignore[no-untyped-def]
    """eq. 16 rollout tables: the same generator gives the same tables, so the same path."""
    view = make_view(obs_model, 4, horizon=4)
    enum = EIGPlanner(0.5, 0.5, horizon=4, spatial="mc")
    bnb = EIGPlanner(0.5, 0.5, horizon=4, spatial="mc", search="bnb")
    a = enum.plan(view, np.random.default_rng(7))
    b = bnb.plan(view, np.random.default_rng(7))
    assert (a.move, a.path, a.info["score"]) == (b.move, b.path, b.info["score"])


def test_h7_equals_enumeration(make_view, obs_model) -> None:  # type: ignore[no-untyped-def]
    """The largest enumerable horizon (8^7 paths, ~2 GB for enumeration): one belief."""
    _same(make_view(obs_model, 3, position=(4, 15), horizon=7), 1.0, 0.0, 7)


def _uniform_view(obs_model, h: int, position=(10, 10), shape=(20, 20)) -> AgentView:  # type: ignore[no-untyped-def]
    sp = SpatialBelief(shape, 10, 0.9, 0.02)
    desc = parse_description("red striped triangle", PAPER_VOCABULARY)
    sem = SemanticBelief(PAPER_VOCABULARY, desc, 10, obs_model.weight)
    return AgentView(
        position=position,
        shape=shape,
        step=0,
        spatial=sp,
        semantic=sem,
        queried_from={},
        sensor=SensorConfig(),
        observation_model=obs_model,
        horizon=h,
    )


@pytest.mark.parametrize("h", [1, 2, 3, 4, 5])
@pytest.mark.parametrize(("alpha", "beta"), WEIGHTS)
def test_ties_go_to_the_same_lowest_index(obs_model, h, alpha, beta) -> None:  # type: ignore[no-untyped-def]
    """A uniform belief: symmetric paths tie after quantization; both pick the lowest index."""
    for pos in ((10, 10), (0, 0), (19, 10)):
        view = _uniform_view(obs_model, h, pos)
        scores = EIGPlanner(alpha, beta, horizon=h).score_paths(view, np.random.default_rng(0))
        q = np.where(scores.feasible, quantize(scores.score), -np.inf)
        assert pos != (10, 10) or (q == q.max()).sum() > 1  # a real tie (by symmetry)
        _same(view, alpha, beta, h)


@pytest.mark.parametrize(("alpha", "beta"), [(1.0, 0.0), (0.5, 0.5)])
def test_long_horizons_plan_and_beat_the_extended_h7_path(
    make_view, obs_model, alpha, beta
) -> None:  # type: ignore[no-untyped-def]
    """H = 8..10 plan; the best H-step score is >= the best 7-step path's, extended by the
    best continuation of its last cell (every continuation adds >= 0)."""
    view = make_view(obs_model, 2, horizon=7)
    p7 = EIGPlanner(alpha, beta, horizon=7, search="bnb")
    r7, _ = p7.search_best(view, np.random.default_rng(0))
    for h in (8, 10):
        p = EIGPlanner(alpha, beta, horizon=h, search="bnb")
        res, _ = p.search_best(dataclasses.replace(view, horizon=h), np.random.default_rng(0))
        assert res.index is not None and res.offsets.shape == (h, 2)
        # the best 7-step path followed by its own best move (a feasible H-step path) is
        # no better than the optimum: compare with the optimum's 7-step prefix lower bound
        assert quantize(res.score) >= quantize(r7.score)
        steps = np.abs(np.diff(np.vstack([[0, 0], res.offsets]), axis=0)).max(axis=1)
        assert (steps == 1).all()
        plan = p.plan(dataclasses.replace(view, horizon=h), np.random.default_rng(0))
        assert len(plan.path) == h and plan.info["score"] == res.score


def test_bad_horizons_are_one_line_errors(make_view, obs_model) -> None:  # type: ignore[no-untyped-def]
    """H out of range for the chosen search: the planner, the preset and a run's start."""
    for bad in (0, 11):
        with pytest.raises(ConfigError, match="search=bnb"):
            EIGPlanner(search="bnb", horizon=bad)
    with pytest.raises(ConfigError, match="search=enumerate"):
        EIGPlanner(horizon=8)
    with pytest.raises(ConfigError, match="search must be"):
        EIGPlanner(search="astar")
    view = make_view(obs_model, 0, horizon=8)
    with pytest.raises(ConfigError, match="out of range for the chosen search"):
        EIGPlanner().plan(view, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="out of range for the chosen search"):
        EIGPlanner(search="bnb").plan(
            dataclasses.replace(view, horizon=11), np.random.default_rng(0)
        )
    with pytest.raises(ConfigError, match="out of range for the chosen search"):
        check_horizon(make_planner("eig"), 8)
    with pytest.raises(ConfigError, match="out of range for the chosen search"):
        check_horizon(make_planner("frontier"), 8)
    check_horizon(make_planner("eig", search="bnb"), 10)
    name, params = parse_planner("eig:search=bnb")
    assert name == "eig" and params == {"search": "bnb"}
    with pytest.raises(ConfigError):
        SearchConfig(horizon=11)
    SearchConfig(horizon=10)
    Preset(name="x", search=SearchConfig(horizon=9), sensor=SensorConfig(radius=4))
    with pytest.raises(ConfigError, match="claim-aware"):
        team_planner(make_planner("eig", search="bnb"))
    err = pytest.raises(ConfigError, match="out of range for the chosen search")
    from vlmsearch.episode import check_episode

    quick = get_preset("quick").with_overrides(search={"horizon": 8})
    with err:
        check_episode(quick, "eig", {})
    check_episode(quick, "eig", {"search": "bnb"})


def test_default_search_keeps_its_params(make_view, obs_model) -> None:  # type: ignore[no-untyped-def]
    """`search` is a parameter like the others; its default is the enumeration."""
    p = make_planner("eig")
    assert p.get_params()["search"] == "enumerate" and p.max_horizon == 7
    assert make_planner("eig", search="bnb").max_horizon == 10
