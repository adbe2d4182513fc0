"""Blur that grows with the viewing distance, as the planner models it (`planning.distance_blur`).

The quantile map of a far look, the (near, far) look-count tables, the planner's scores
against a per-path evaluation of the same tables, and the identity with slope 0.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.config import BlurConfig, SensorConfig
from vlmsearch.errors import ConfigError
from vlmsearch.planning import AgentView, EIGPlanner, SemanticState
from vlmsearch.planning.distance_blur import DistanceBlur, look_pairs, pair_grid, pair_sums
from vlmsearch.planning.paths import MOVE_OFFSETS
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.world import PAPER_VOCABULARY, parse_description

SLOPE = BlurConfig(distance_slope=0.6)
Cell = tuple[int, int]


def _with_blur(view: AgentView, blur: BlurConfig) -> AgentView:
    return dataclasses.replace(view, blur=blur)


# -- the quantile map ------------------------------------------------------------------------


@pytest.mark.parametrize(("low", "high"), [(0.0, 1.0), (0.2, 0.7), (0.0, 0.5)])
@pytest.mark.parametrize("slope", [0.1, 0.35, 0.6])
def test_far_quantile_is_the_quantile_of_the_distance_blur(low, high, slope) -> None:  # type: ignore[no-untyped-def]
    """u' = clip(1 − (min(1, b(u) + s·d) − low)/(high − low), 0, 1), b(u) = low + (1−u)·width."""
    model = DistanceBlur(slope, low, high, far=1)
    u = np.linspace(0.0, 1.0, 101)
    for d in (0, 1, 2, 3):
        b = low + (1.0 - u) * (high - low)
        want = np.clip(1.0 - (np.minimum(1.0, b + slope * d) - low) / (high - low), 0.0, 1.0)
        np.testing.assert_allclose(model.quantile(u, d), want, atol=1e-12)
    if (low, high) == (0.0, 1.0):
        np.testing.assert_allclose(model.quantile(u, 1), np.maximum(0.0, u - slope))
    np.testing.assert_array_equal(model.quantile(u, 0), u)


def test_a_fixed_blur_level_puts_every_far_look_at_the_lowest_quantile() -> None:
    model = DistanceBlur(0.2, 0.4, 0.4, far=1)
    np.testing.assert_array_equal(model.quantile([0.1, 0.9], 1), [0.0, 0.0])


def test_the_model_exists_only_where_distance_blurs_a_look() -> None:
    assert DistanceBlur.from_config(BlurConfig(), 1) is None
    assert DistanceBlur.from_config(SLOPE, 0) is None  # every look from the object's own cell
    got = DistanceBlur.from_config(SLOPE, 2)
    assert got is not None and got.far == 2 and got.slope == 0.6  # worst case of the ring
    with pytest.raises(ConfigError):
        DistanceBlur(0.0, 0.0, 1.0, 1)


def test_blur_config_validates_the_slope() -> None:
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="distance_slope"):
            BlurConfig(distance_slope=bad)
    assert BlurConfig().distance_slope == 0.0


# -- look-count pairs ------------------------------------------------------------------------


@pytest.mark.parametrize(("k_max", "near_max"), [(5, 1), (5, 5), (3, 2), (1, 1)])
def test_pairs_and_their_sums(k_max: int, near_max: int) -> None:
    pairs = look_pairs(k_max, near_max)
    assert len({tuple(p) for p in pairs}) == len(pairs)
    assert all(1 <= a + b <= k_max and a <= near_max for a, b in pairs)
    grid = pair_grid(k_max, near_max)
    for i, (a, b) in enumerate(pairs):
        assert grid[a, b] == i + 1
    assert grid[0, 0] == 0
    rng = np.random.default_rng(0)
    near, far = rng.random((4, k_max, 3)), rng.random((4, k_max, 3))
    got = pair_sums(near, far, pairs)
    for i, (a, b) in enumerate(pairs):
        want = near[:, :a].sum(axis=1) + far[:, a : a + b].sum(axis=1)
        np.testing.assert_allclose(got[:, i], want, atol=1e-12)


# -- gain tables -----------------------------------------------------------------------------


def _gain(obs_model, state: SemanticState, distance, near_max=None) -> SemanticGainModel:  # type: ignore[no-untyped-def]
    return SemanticGainModel.create(
        obs_model,
        state.attributes,
        state.targets,
        k_max=5,
        rng=np.random.default_rng(3),
        n_samples=512,
        distance=distance,
        near_max=near_max,
    )


def test_near_only_looks_are_the_one_range_gains(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    """g(k, 0) by distance is g(k) of the 1-D tables: near looks are the base quantiles."""
    view = make_view(obs_model, 4, n_known=4)
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    g1, n1 = _gain(obs_model, state, None).gains_by_answers(state)
    g2, n2 = _gain(obs_model, state, DistanceBlur(0.6, 0.0, 1.0, 1), 5).gains_by_answers(state)
    assert g2.shape == (4, 6, 6) and n2.shape == (6, 6)
    np.testing.assert_allclose(g2[:, :, 0], g1, atol=1e-12)
    np.testing.assert_allclose(n2[:, 0], n1, atol=1e-12)


def test_far_looks_are_worth_less_and_the_slope_orders_them(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = make_view(obs_model, 4, n_known=4)
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    gains = []
    for slope in (0.2, 0.6, 1.0):
        g, n = _gain(obs_model, state, DistanceBlur(slope, 0.0, 1.0, 1), 1).tables(state, 0.9)
        assert np.all(g[:, 1, 0] > g[:, 0, 1]) and n[1, 0] > n[0, 1] > 0
        gains.append(g[:, 0, 1])
    # a gentler slope keeps more far looks in sharper bins (the expected drop of a tempered
    # answer is not monotone in the bin everywhere, so only the clear pair is compared)
    assert np.all(gains[0] > gains[1])
    # blur 1 whatever the draw: a far look is one from the blurriest bin
    g, _ = _gain(obs_model, state, DistanceBlur(1.0, 0.0, 1.0, 1), 1).gains_by_answers(state)
    assert np.all(g[:, 0, 1] < g[:, 1, 0])


# -- the planner -----------------------------------------------------------------------------


def _two_candidate_view(obs_model, blur: BlurConfig) -> AgentView:  # type: ignore[no-untyped-def]
    """Two known candidates and N = 2 (no discovery value): one beside the robot, one far."""
    shape, n_total = (20, 20), 2
    sp = SpatialBelief(shape, n_total, 0.9, 0.02)
    desc = parse_description("red striped triangle", PAPER_VOCABULARY)
    sem = SemanticBelief(PAPER_VOCABULARY, desc, n_total, obs_model.weight)
    rng = np.random.default_rng(1)
    for c in ((10, 11), (2, 2)):
        sp.update(np.array([c]), np.array([True]))
        dist = {f.name: rng.dirichlet(np.ones(f.k) * 2.0) for f in PAPER_VOCABULARY}
        sem.update(c, dist, 0.5)
    return AgentView(
        position=(10, 10),
        shape=shape,
        step=3,
        spatial=sp,
        semantic=sem,
        queried_from={},
        sensor=SensorConfig(),
        observation_model=obs_model,
        horizon=1,
        blur=blur,
    )


def test_a_look_from_the_candidates_cell_is_worth_more_than_one_beside_it(obs_model) -> None:  # type: ignore[no-untyped-def]
    """H = 1: (0, 1) steps onto the candidate (d = 0), (1, 0) beside it (d = 1), (0, -1) away."""
    moves = [(int(dx), int(dy)) for dx, dy in MOVE_OFFSETS]
    onto, beside, away = moves.index((0, 1)), moves.index((1, 0)), moves.index((0, -1))
    planner = EIGPlanner(alpha=0.0, beta=1.0, horizon=1)
    flat = planner.score_paths(
        _two_candidate_view(obs_model, BlurConfig()), np.random.default_rng(0)
    )
    assert flat.score[onto] == flat.score[beside] > 0.0 == flat.score[away]
    planner = EIGPlanner(alpha=0.0, beta=1.0, horizon=1)
    blurred = planner.score_paths(_two_candidate_view(obs_model, SLOPE), np.random.default_rng(0))
    assert blurred.score[onto] > blurred.score[beside] > 0.0 == blurred.score[away]
    assert blurred.score[onto] == pytest.approx(flat.score[onto], rel=0.05)
    assert blurred.opportunities_by_distance(onto)[0] == {(10, 11): (1, 0)}
    assert blurred.opportunities_by_distance(beside)[0] == {(10, 11): (0, 1)}
    with pytest.raises(ConfigError, match="distance"):
        flat.opportunities_by_distance(onto)


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize("blur", [BlurConfig(), BlurConfig(low=0.1, high=0.8)])
def test_slope_zero_scores_are_bit_identical(obs_model, make_view, requery, blur) -> None:  # type: ignore[no-untyped-def]
    """No distance blur (or an imaging radius of 0) → the one-range planner, bit for bit."""
    for sensor in (SensorConfig(), SensorConfig(radius=2, image_radius=0)):
        view = make_view(obs_model, 6, n_known=4, requery=requery, sensor=sensor)
        base = EIGPlanner().score_paths(view, np.random.default_rng(0))
        same = EIGPlanner().score_paths(_with_blur(view, blur), np.random.default_rng(0))
        np.testing.assert_array_equal(base.score, same.score)
        assert not same.by_distance
    view = make_view(obs_model, 6, n_known=4, requery=requery, sensor=SensorConfig(image_radius=0))
    base = EIGPlanner().score_paths(view, np.random.default_rng(0))
    zero_ri = EIGPlanner().score_paths(_with_blur(view, SLOPE), np.random.default_rng(0))
    np.testing.assert_array_equal(base.score, zero_ri.score)


def test_the_spatial_only_planner_ignores_distance_blur(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = make_view(obs_model, 2)
    a = EIGPlanner(alpha=1.0, beta=0.0).score_paths(view, np.random.default_rng(0))
    b = EIGPlanner(alpha=1.0, beta=0.0).score_paths(
        _with_blur(view, SLOPE), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(a.score, b.score)


def test_at_most_ten_known_candidates_are_tracked_by_distance(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = _with_blur(make_view(obs_model, 9, n_known=14, n_total=20), SLOPE)
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    known, _ = scores.opportunities_by_distance(int(np.argmax(scores.score)))
    assert len(known) == 10
