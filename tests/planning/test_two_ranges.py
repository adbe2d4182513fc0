"""Two sensor ranges: looks over the detection radius R, query opportunities over R_img <= R.

With blur that grows with the viewing distance, opportunities are also split into near (from
the candidate's own cell) and far ones, and scored by the (near, far) tables.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vlmsearch.config import BlurConfig, SensorConfig
from vlmsearch.planning import EIGPlanner, SemanticState, semantic_eig_path, spatial_eig_exact
from vlmsearch.planning.paths import move_sequences

RADII = [(1, 0), (2, 0), (2, 1), (2, 2)]  # (detection R, imaging R_img)
SLOPE = BlurConfig(distance_slope=0.6)
Cell = tuple[int, int]


def direct_opportunities(
    path: list[Cell], cell: Cell, reach: int, used: frozenset[Cell], requery: bool
) -> int:
    """The episode's query policy along `path`: steps within `reach` of `cell` that query it."""
    m, seen = 0, set()
    for pos in path:
        if max(abs(pos[0] - cell[0]), abs(pos[1] - cell[1])) > reach:
            continue
        if requery or (pos not in seen and pos not in used):
            m += 1
        seen.add(pos)
    return m


def sampled_paths(scores, position, n, seed):  # type: ignore[no-untyped-def]
    offsets, _ = move_sequences(scores.horizon)
    feasible = np.nonzero(scores.feasible)[0]
    for i in np.random.default_rng(seed).choice(feasible, n, replace=False):
        rel = offsets[i].astype(int) + np.array(position)
        yield int(i), [(int(x), int(y)) for x, y in rel]


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "ri"), RADII)
def test_batch_scores_equal_per_path(obs_model, make_view, r, ri, requery) -> None:  # type: ignore[no-untyped-def]
    """α·I_sp over radius R plus β·I_sem over R_img, for every sampled path."""
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = make_view(obs_model, 7, n_known=4, requery=requery, sensor=sensor)
    planner = EIGPlanner(alpha=0.5, beta=0.5)
    scores = planner.score_paths(view, np.random.default_rng(0))
    assert planner._gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    p_d, p_fa = sensor.p_detect, sensor.p_false_alarm
    for i, path in sampled_paths(scores, view.position, 60, 2):
        i_sp = spatial_eig_exact(view.spatial.p, path, r, p_d, p_fa)
        i_sem = semantic_eig_path(planner._gain, state, view.spatial.p, path, ri, p_d, requery)
        assert scores.score[i] == pytest.approx(0.5 * i_sp + 0.5 * i_sem, abs=1e-10)
        got_sp, got_sem = scores.components(i)
        assert got_sp == pytest.approx(i_sp, abs=1e-10)
        assert got_sem == pytest.approx(i_sem, abs=1e-10)


@pytest.mark.parametrize("slope", [0.0, 0.6])
@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "ri"), RADII)
def test_predicted_opportunities_follow_the_query_policy(
    obs_model, make_view, r, ri, requery, slope
) -> None:  # type: ignore[no-untyped-def]
    """`PathScores.opportunities`: candidates and discoveries counted as the episode queries;
    with distance blur also `opportunities_by_distance`, split into near (d = 0) and far."""
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = make_view(obs_model, 11, n_known=5, requery=requery, sensor=sensor, position=(3, 4))
    view = dataclasses.replace(view, blur=BlurConfig(distance_slope=slope))
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    split = scores.by_distance
    assert split == (slope > 0 and ri > 0)
    known_cells = set(view.semantic.candidate_ids)
    w, h = view.shape
    for i, path in sampled_paths(scores, view.position, 80, 3):
        known, new = scores.opportunities(i)
        assert set(known) == known_cells  # all nearby and valuable here
        for cell, m in known.items():
            used = view.queried_from.get(cell, frozenset())
            assert m == direct_opportunities(path, cell, ri, used, requery)
        expected = {}
        for x in range(w):
            for y in range(h):
                m = direct_opportunities(path, (x, y), ri, frozenset(), requery)
                if m and (x, y) not in known_cells:
                    expected[(x, y)] = m
        assert new == expected
        if not split:
            continue
        known2, new2 = scores.opportunities_by_distance(i)
        for cell, nf in known2.items():
            used = view.queried_from.get(cell, frozenset())
            assert nf == split_opportunities(path, cell, ri, used, requery)
        assert new2 == {c: split_opportunities(path, c, ri, frozenset(), requery) for c in new}


@pytest.mark.parametrize("requery", [False, True])
def test_full_imaging_range_scores_are_the_radius_only_scores(
    obs_model, make_view, requery
) -> None:  # type: ignore[no-untyped-def]
    for r in (1, 2):
        one = make_view(obs_model, 5, requery=requery, sensor=SensorConfig(radius=r))
        two = make_view(
            obs_model, 5, requery=requery, sensor=SensorConfig(radius=r, image_radius=r)
        )
        a = EIGPlanner().score_paths(one, np.random.default_rng(0)).score
        b = EIGPlanner().score_paths(two, np.random.default_rng(0)).score
        np.testing.assert_array_equal(a, b)


def test_a_shorter_camera_values_fewer_paths(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    """With R_img = 0 only paths that step onto a cell can query what is there."""
    view = make_view(obs_model, 3, sensor=SensorConfig(radius=2, image_radius=0))
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    wide = make_view(obs_model, 3, sensor=SensorConfig(radius=2))
    wide_scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(wide, np.random.default_rng(0))
    ok = scores.feasible
    assert np.all(scores.score[ok] <= wide_scores.score[ok] + 1e-12)
    assert scores.score[ok].max() < wide_scores.score[ok].max()


# -- distance blur: near and far looks ------------------------------------------------------


def split_opportunities(
    path: list[Cell], cell: Cell, reach: int, used: frozenset[Cell], requery: bool
) -> tuple[int, int]:
    """The episode's query policy along `path`, split by viewing distance: (d = 0, d >= 1)."""
    near = far = 0
    seen: set[Cell] = set()
    for pos in path:
        d = max(abs(pos[0] - cell[0]), abs(pos[1] - cell[1]))
        if d > reach:
            continue
        if requery or (pos not in seen and pos not in used):
            near, far = (near + 1, far) if d == 0 else (near, far + 1)
        seen.add(pos)
    return near, far


def per_path_semantic(gain, state, p, path, reach, p_d, requery) -> float:  # type: ignore[no-untyped-def]
    """Σ_j G_j(m_n, m_f) + Σ_c p_c G_new(m_n, m_f), counted directly along one path."""
    g_known, g_new = gain.tables(state, p_d)
    total = 0.0
    for j, cell in enumerate(state.cells):
        n, f = split_opportunities(path, cell, reach, state.queried_from[j], requery)
        total += float(g_known[j, n, f])
    known = set(state.cells)
    w, h = p.shape
    for x in range(w):
        for y in range(h):
            if (x, y) in known:
                continue
            n, f = split_opportunities(path, (x, y), reach, frozenset(), requery)
            total += float(p[x, y]) * float(g_new[n, f])
    return total


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "ri"), [(1, 1), (2, 1), (2, 2)])
def test_batch_scores_equal_the_per_path_distance_model(
    obs_model, make_view, r, ri, requery
) -> None:  # type: ignore[no-untyped-def]
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = make_view(obs_model, 7, n_known=4, requery=requery, sensor=sensor)
    view = dataclasses.replace(view, blur=SLOPE)
    planner = EIGPlanner(alpha=0.5, beta=0.5)
    scores = planner.score_paths(view, np.random.default_rng(0))
    assert scores.by_distance and planner._gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    p_d, p_fa = sensor.p_detect, sensor.p_false_alarm
    for i, path in sampled_paths(scores, view.position, 60, 2):
        i_sp = spatial_eig_exact(view.spatial.p, path, r, p_d, p_fa)
        i_sem = per_path_semantic(planner._gain, state, view.spatial.p, path, ri, p_d, requery)
        assert scores.score[i] == pytest.approx(0.5 * i_sp + 0.5 * i_sem, abs=1e-10)
        got_sp, got_sem = scores.components(i)
        assert got_sp == pytest.approx(i_sp, abs=1e-10)
        assert got_sem == pytest.approx(i_sem, abs=1e-10)
