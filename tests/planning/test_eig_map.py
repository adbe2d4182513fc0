"""The EIG planner on a known map: only feasible paths, both EIG terms with line of sight.

References are brute force on small random maps: every feasible path enumerated with the
map's motion rule, its exact spatial EIG from line-of-sight look counts, its semantic term
counted directly along the path (the camera images a candidate only in line of sight), and
the joint Monte Carlo of eq. 17 for the decomposition's documented gap.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.config import BlurConfig, SensorConfig
from vlmsearch.numerics import argmax_first
from vlmsearch.planning import (
    AgentView,
    EIGPlanner,
    SemanticState,
    enumerate_paths,
    look_counts,
    semantic_eig_path,
    semantic_eig_reference,
    spatial_eig_exact,
)
from vlmsearch.planning.eig import map_window
from vlmsearch.planning.query_policy import first_look, make_query_policy
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.planning.tree import path_tree
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.actions import MOVES
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.visibility import Visibility, visibility

Cell = tuple[int, int]
DESC = parse_description("red striped triangle", PAPER_VOCABULARY)


def random_plan(rng: np.random.Generator, shape: tuple[int, int], density: float) -> FloorPlan:
    return FloorPlan(rng.random(shape) > density, name="random")


def rooms_plan() -> FloorPlan:
    """A 14×12 plan: a wall at x = 6 with a door, a wall at y = 6 with a door (rectilinear)."""
    free = np.ones((14, 12), dtype=bool)
    free[6, :] = False
    free[6, 3] = True
    free[:6, 6] = False
    free[2, 6] = True
    return FloorPlan(free, name="rooms")


def map_view(  # type: ignore[no-untyped-def]
    model,
    seed: int,
    plan: FloorPlan,
    *,
    horizon: int = 4,
    n_known: int = 3,
    n_total: int = 8,
    requery: bool = False,
    sensor: SensorConfig | None = None,
    position: Cell | None = None,
) -> AgentView:
    """A mid-episode view on `plan`: walls p = 0, candidates on free cells near the robot."""
    rng = np.random.default_rng(seed)
    sensor = sensor if sensor is not None else SensorConfig()
    free = plan.free
    if position is None:
        movable = np.argwhere(plan.move_table.any(axis=2))
        centre = np.array(plan.shape) // 2
        near = movable[np.abs(movable - centre).max(axis=1) <= 3]
        pick = near if len(near) else movable
        position = tuple(int(v) for v in pick[rng.integers(len(pick))])  # type: ignore[assignment]
    assert position is not None
    prior = rng.beta(0.6, 4.0, size=plan.shape) * free
    sp = SpatialBelief(plan.shape, n_total, sensor.p_detect, sensor.p_false_alarm, prior=prior)
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight)
    cells = [
        (int(x), int(y))
        for x, y in plan.free_cells()
        if max(abs(x - position[0]), abs(y - position[1])) <= 3 and (x, y) != position
    ]
    chosen = sorted(cells[i] for i in rng.choice(len(cells), min(n_known, len(cells)), False))
    queried = {}
    for c in chosen:
        for _ in range(int(rng.integers(1, 3))):
            dist = {f.name: rng.dirichlet(np.ones(f.k) * 2.0) for f in PAPER_VOCABULARY}
            sem.update(c, dist, float(rng.uniform(0.1, 0.9)))
        queried[c] = frozenset({c, (c[0] + 1, c[1])})
    return AgentView(
        position=position,
        shape=plan.shape,
        step=20,
        spatial=sp,
        semantic=sem,
        queried_from=queried,
        sensor=sensor,
        observation_model=model,
        horizon=horizon,
        requery_same_cell=requery,
        floor_plan=plan,
    )


def feasible_paths(plan: FloorPlan, start: Cell, horizon: int) -> dict[int, list[Cell]]:
    """Every path of `horizon` moves the map allows, by its base-8 sequence index."""
    out: dict[int, list[Cell]] = {}

    def walk(pos: Cell, index: int, path: list[Cell]) -> None:
        if len(path) == horizon:
            out[index] = path
            return
        for m, (dx, dy) in enumerate(MOVES):
            if plan.can_move(pos, (dx, dy)):
                nxt = (pos[0] + dx, pos[1] + dy)
                walk(nxt, index * 8 + m, [*path, nxt])

    walk(start, 0, [])
    return out


def _looks(  # type: ignore[no-untyped-def]
    path: list[Cell], cell: Cell, reach: int, used: frozenset[Cell], requery: bool, vis
) -> tuple[int, int]:
    """(near, far) query opportunities for `cell` along `path`: the camera's rule, with sight."""
    near = far = 0
    seen: set[Cell] = set()
    for pos in path:
        if vis.images(pos, cell, reach) and (requery or (pos not in seen and pos not in used)):
            d = max(abs(pos[0] - cell[0]), abs(pos[1] - cell[1]))
            near, far = (near + 1, far) if d == 0 else (near, far + 1)
        seen.add(pos)
    return near, far


def _step_loss(view, gain, state, policy, pos, ri, p_d, vis) -> float:  # type: ignore[no-untyped-def]
    """What a per-step cap drops at `pos`, enumerated over the objects it sees there."""
    split = gain.distance is not None
    a_known = policy.truncate(gain.gains_by_answers(state)[0], split)
    a_new = policy.truncate(gain.gains_by_answers(state)[1], split, discovery=True)
    known_first, new_first = first_look(a_known, split), first_look(a_new, split)
    index = {c: j for j, c in enumerate(state.cells)}
    values, presence = [], []
    for dx, dy in itertools.product(range(-ri, ri + 1), repeat=2):
        c = (pos[0] + dx, pos[1] + dy)
        if not vis.images(pos, c, ri):
            continue
        kind = 0 if (dx, dy) == (0, 0) else 1
        if c in index:
            j = index[c]
            used = not view.requery_same_cell and pos in state.queried_from[j]
            values.append(known_first[j, kind])
            presence.append(0.0 if used else p_d)
        else:
            values.append(new_first[kind])
            presence.append(float(view.spatial.p[c]) * p_d)
    total = 0.0
    for present in itertools.product([0, 1], repeat=len(values)):
        prob = np.prod([q if x else 1 - q for x, q in zip(present, presence, strict=True)])
        vals = sorted((v for x, v in zip(present, values, strict=True) if x), reverse=True)
        total += prob * sum(vals[policy.per_step :])
    return float(total)


def direct_semantic(view, gain, state, policy, path, ri, p_d, vis) -> float:  # type: ignore[no-untyped-def]
    """I_sem of one path counted directly (every policy, distance blur), line of sight."""
    g_known, g_new = gain.tables(state, p_d, policy)
    split = gain.distance is not None
    total = 0.0
    for j, cell in enumerate(state.cells):
        n, f = _looks(path, cell, ri, state.queried_from[j], view.requery_same_cell, vis)
        total += float(g_known[j, n, f] if split else g_known[j, n + f])
    known = set(state.cells)
    w, h = view.shape
    for x, y in itertools.product(range(w), range(h)):
        if (x, y) not in known:
            n, f = _looks(path, (x, y), ri, frozenset(), view.requery_same_cell, vis)
            total += float(view.spatial.p[x, y]) * float(g_new[n, f] if split else g_new[n + f])
    if policy.per_step is not None:
        for t, pos in enumerate(path):
            if view.requery_same_cell or pos not in path[:t]:
                total -= _step_loss(view, gain, state, policy, pos, ri, p_d, vis)
    return total


# -- motion ------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_only_the_maps_paths_are_feasible(obs_model, seed: int) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    plan = random_plan(rng, (11, 10), 0.35)
    view = map_view(obs_model, seed, plan, horizon=3)
    scores = EIGPlanner().score_paths(view, np.random.default_rng(0))
    assert set(np.flatnonzero(scores.feasible)) == set(feasible_paths(plan, view.position, 3))


def test_never_an_infeasible_first_move(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Many starts on random maps (dense walls, corners to cut): every first move allowed."""
    n_moves = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        plan = random_plan(rng, (12, 12), 0.4)
        planner = EIGPlanner(alpha=0.5, beta=0.5, horizon=3)
        starts = np.argwhere(plan.move_table.any(axis=2))
        for k in rng.choice(len(starts), min(12, len(starts)), replace=False):
            start = (int(starts[k][0]), int(starts[k][1]))
            view = map_view(obs_model, seed, plan, horizon=3, position=start)
            result = planner.plan(view, np.random.default_rng(0))
            assert plan.can_move(start, result.move), (seed, start, result.move)
            pos = start
            for cell in result.path:  # the whole planned path is walkable
                assert plan.can_move(pos, (cell[0] - pos[0], cell[1] - pos[1]))
                pos = cell
            n_moves += 1
    assert n_moves >= 80


def test_a_walled_in_plan_has_no_move(obs_model) -> None:  # type: ignore[no-untyped-def]
    free = np.zeros((5, 5), dtype=bool)
    free[2, 2] = True
    plan = FloorPlan(free)
    view = map_view(obs_model, 0, plan, horizon=2, position=(2, 2), n_known=0)
    result = EIGPlanner(horizon=2).plan(view, np.random.default_rng(0))
    assert result.move == (0, 0) and result.path == ()


# -- spatial term: brute force with line-of-sight look counts ------------------------------------


def test_look_counts_follow_the_visibility_table() -> None:
    free = np.ones((5, 5), dtype=bool)
    free[2, 1:4] = False  # a wall between x = 1 and x = 3
    plan = FloorPlan(free)
    vis = visibility(plan, 2)
    k = look_counts([(1, 2), (0, 2)], (5, 5), 2, vis)
    assert k[3, 2] == 0 and k[2, 2] == 0  # behind the wall, and the wall itself
    assert k[1, 2] == 2 and k[0, 0] == 2
    open_k = look_counts([(1, 2), (0, 2)], (5, 5), 2, visibility(FloorPlan.open(5, 5), 2))
    np.testing.assert_array_equal(open_k, look_counts([(1, 2), (0, 2)], (5, 5), 2))


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "seed"), [(1, 0), (1, 1), (2, 2), (2, 3), (3, 4)])
def test_spatial_scores_and_choice_equal_brute_force(obs_model, r, seed, requery) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    plan = random_plan(rng, (12, 11), 0.3)
    sensor = SensorConfig(radius=r)
    view = map_view(obs_model, seed, plan, horizon=4, sensor=sensor, requery=requery)
    planner = EIGPlanner(alpha=1.0, beta=0.0)
    scores = planner.score_paths(view, np.random.default_rng(0))
    vis = visibility(plan, r)
    paths = feasible_paths(plan, view.position, 4)
    brute = np.full(8**4, -np.inf)
    for i, path in paths.items():
        brute[i] = spatial_eig_exact(
            view.spatial.p, path, r, sensor.p_detect, sensor.p_false_alarm, vis
        )
        assert scores.score[i] == pytest.approx(brute[i], abs=1e-10)
    best = argmax_first(brute)
    result = planner.plan(view, np.random.default_rng(0))
    assert result.path == tuple(paths[best])
    assert result.info["score"] == pytest.approx(brute[best], abs=1e-10)
    assert result.info["I_sp"] == pytest.approx(brute[best], abs=1e-10)


@pytest.mark.parametrize(("table", "chunk"), [(0, 1 << 22), (1 << 23, 64), (0, 64)])
def test_every_way_of_building_the_sighted_codes_agrees(  # type: ignore[no-untyped-def]
    obs_model, monkeypatch, table, chunk
) -> None:
    """The decrement table or per-prefix gathers, dense or in blocks: the same codes."""
    import vlmsearch.planning.eig as eig_module
    import vlmsearch.planning.tree as tree_module

    rng = np.random.default_rng(8)
    plan = random_plan(rng, (12, 12), 0.3)
    sensor = SensorConfig(radius=2, image_radius=1)
    view = map_view(obs_model, 8, plan, horizon=4, sensor=sensor, n_known=4)
    base = EIGPlanner().score_paths(view, np.random.default_rng(0))
    monkeypatch.setattr(tree_module, "_TABLE", table)
    monkeypatch.setattr(tree_module, "_CHUNK", chunk)
    eig_module._WINDOW_CACHE.clear()
    other = EIGPlanner().score_paths(view, np.random.default_rng(0))
    eig_module._WINDOW_CACHE.clear()
    assert other._tables.codes is not None
    np.testing.assert_array_equal(other.score, base.score)


def test_walls_hide_cells_the_open_grid_would_count(obs_model) -> None:  # type: ignore[no-untyped-def]
    """R = 2 behind a wall: the open-grid count is wrong and the map's codes differ."""
    free = np.ones((12, 12), dtype=bool)
    free[7, 2:10] = False
    plan = FloorPlan(free)
    sensor = SensorConfig(radius=2)
    view = map_view(obs_model, 1, plan, horizon=3, sensor=sensor, position=(6, 6))
    tree = path_tree(3, 2, False, 2)
    assert map_window(plan, view.position, tree).codes is not None
    on_map = EIGPlanner(alpha=1.0, beta=0.0).score_paths(view, np.random.default_rng(0))
    blind = EIGPlanner(alpha=1.0, beta=0.0).score_paths(
        dataclasses.replace(view, floor_plan=None), np.random.default_rng(0)
    )
    ok = on_map.feasible
    assert np.all(on_map.score[ok] <= blind.score[ok] + 1e-12)  # fewer looks, never more
    assert (on_map.score[ok] < blind.score[ok] - 1e-9).any()


def test_rectilinear_rooms_at_radius_one_keep_the_open_grid_codes(obs_model) -> None:  # type: ignore[no-untyped-def]
    """No free cell of a 3×3 footprint is out of sight behind straight walls: fast path."""
    plan = rooms_plan()
    tree = path_tree(4, 1, False, 1)
    for x, y in plan.free_cells():
        assert map_window(plan, (int(x), int(y)), tree).codes is None
    view = map_view(obs_model, 2, plan, position=(5, 3), sensor=SensorConfig(radius=1))
    scores = EIGPlanner(alpha=1.0, beta=0.0).score_paths(view, np.random.default_rng(0))
    vis = visibility(plan, 1)
    for i, path in feasible_paths(plan, view.position, 4).items():
        want = spatial_eig_exact(view.spatial.p, path, 1, 0.9, 0.02, vis)
        assert scores.score[i] == pytest.approx(want, abs=1e-10)


# -- semantic term: per-path count with sight; joint Monte Carlo gap ------------------------------

#: (policy, detection R, imaging R_img): the budget's loss is enumerated over the objects a
#: pose sees, 2^((2 R_img + 1)^2) cases, so only with R_img = 1
CASES = [
    (spec, r, ri)
    for spec in ("every", "selective:tau=0.02", "budget:k=1")
    for r, ri in ((1, 1), (2, 1), (2, 2))
    if not (spec.startswith("budget") and ri > 1)
]


@pytest.mark.parametrize("slope", [0.0, 0.6])
@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("spec", "r", "ri"), CASES)
def test_both_terms_equal_the_direct_count_on_maps(  # type: ignore[no-untyped-def]
    obs_model, spec, slope, requery, r, ri
) -> None:
    rng = np.random.default_rng(7 + r + 3 * ri)
    plan = random_plan(rng, (11, 11), 0.3)
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = map_view(obs_model, 5 + r, plan, horizon=3, sensor=sensor, requery=requery, n_known=4)
    policy = make_query_policy(spec)
    view = dataclasses.replace(view, blur=BlurConfig(distance_slope=slope), query_policy=policy)
    planner = EIGPlanner(alpha=0.5, beta=0.5, semantic_samples=512)
    scores = planner.score_paths(view, np.random.default_rng(0))
    gain = planner._gain
    assert gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    vis = visibility(plan, r)
    p_d, p_fa = sensor.p_detect, sensor.p_false_alarm
    paths = feasible_paths(plan, view.position, 3)
    for i in np.random.default_rng(2).choice(sorted(paths), min(10, len(paths)), replace=False):
        path = paths[int(i)]
        i_sp = spatial_eig_exact(view.spatial.p, path, r, p_d, p_fa, vis)
        i_sem = direct_semantic(view, gain, state, policy, path, ri, p_d, vis)
        assert scores.score[i] == pytest.approx(0.5 * i_sp + 0.5 * i_sem, abs=1e-10)
        assert scores.components(int(i)) == pytest.approx((i_sp, i_sem), abs=1e-10)


@pytest.mark.parametrize("requery", [False, True])
def test_semantic_batch_equals_the_per_path_approximation(obs_model, requery) -> None:  # type: ignore[no-untyped-def]
    """`semantic_eig_path` with the visibility table is the planner's semantic term."""
    rng = np.random.default_rng(11)
    plan = random_plan(rng, (12, 12), 0.3)
    sensor = SensorConfig(radius=2, image_radius=2)
    view = map_view(obs_model, 3, plan, horizon=4, sensor=sensor, requery=requery, n_known=4)
    planner = EIGPlanner(alpha=0.0, beta=1.0, semantic_samples=512)
    scores = planner.score_paths(view, np.random.default_rng(0))
    assert planner._gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    vis = visibility(plan, 2)
    paths = feasible_paths(plan, view.position, 4)
    for i in np.random.default_rng(4).choice(sorted(paths), min(60, len(paths)), replace=False):
        want = semantic_eig_path(
            planner._gain, state, view.spatial.p, paths[int(i)], 2, 0.9, requery, vis
        )
        assert scores.score[i] == pytest.approx(want, abs=1e-10)


def test_predicted_opportunities_need_line_of_sight(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    plan = random_plan(rng, (11, 11), 0.3)
    sensor = SensorConfig(radius=2, image_radius=2)
    view = map_view(obs_model, 9, plan, horizon=4, sensor=sensor, n_known=5)
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    vis = visibility(plan, 2)
    known_cells = set(view.semantic.candidate_ids)
    paths = feasible_paths(plan, view.position, 4)
    for i in np.random.default_rng(1).choice(sorted(paths), min(40, len(paths)), replace=False):
        path = paths[int(i)]
        known, new = scores.opportunities(int(i))
        for cell, m in known.items():
            used = view.queried_from.get(cell, frozenset())
            assert m == sum(_looks(path, cell, 2, used, False, vis))
        expected = {}
        for x, y in plan.free_cells():
            c = (int(x), int(y))
            m = sum(_looks(path, c, 2, frozenset(), False, vis))
            if m and c not in known_cells:
                expected[c] = m
        assert new == expected


def test_a_candidate_behind_a_wall_is_never_imaged(obs_model) -> None:  # type: ignore[no-untyped-def]
    free = np.ones((9, 9), dtype=bool)
    free[5, :] = False  # a full wall: x >= 6 is another room the robot cannot reach or see
    plan = FloorPlan(free)
    sensor = SensorConfig(radius=2)
    view = map_view(obs_model, 0, plan, horizon=3, sensor=sensor, position=(4, 4), n_known=0)
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 8, obs_model.weight)
    dist = {f.name: np.full(f.k, 1.0 / f.k) for f in PAPER_VOCABULARY}
    sem.update((6, 4), dist, 0.5)
    view = dataclasses.replace(view, semantic=sem, queried_from={(6, 4): frozenset()})
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    for i in np.flatnonzero(scores.feasible)[::7]:
        known, new = scores.opportunities(int(i))
        assert known.get((6, 4), 0) == 0
        assert all(c[0] < 5 for c in new)
    blind = EIGPlanner(alpha=0.0, beta=1.0).score_paths(
        dataclasses.replace(view, floor_plan=None), np.random.default_rng(0)
    )
    ok = scores.feasible
    assert max(blind.opportunities(int(i))[0].get((6, 4), 0) for i in np.flatnonzero(ok)) > 0


def _belief(model, rng, n_total, n_known, shape=(6, 6)):  # type: ignore[no-untyped-def]
    """`test_semantic_eig.random_belief`, draw for draw (the same cases as the open grid)."""
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight)
    cells: set[Cell] = set()
    while len(cells) < n_known:
        cells.add((int(rng.integers(shape[0])), int(rng.integers(shape[1]))))
    queried = {}
    for c in sorted(cells):
        for _ in range(int(rng.integers(1, 4))):
            dist = {f.name: rng.dirichlet(np.ones(f.k) * 1.5) for f in PAPER_VOCABULARY}
            sem.update(c, dist, float(rng.uniform(0, 1)))
        queried[c] = frozenset({c})
    return sem, queried


def _walls_around(rng, shape, keep, paths) -> FloorPlan:  # type: ignore[no-untyped-def]
    """Random walls (three cells in ten) that leave `keep` and every path walkable."""
    free = rng.random(shape) > 0.3
    for c in keep:
        free[c] = True
    for path in paths:
        for a, b in itertools.pairwise(path):
            free[a] = free[b] = True
            if a[0] != b[0] and a[1] != b[1] and not (free[b[0], a[1]] or free[a[0], b[1]]):
                free[b[0], a[1]] = True  # no squeeze between two walls
    return FloorPlan(free)


def test_approximation_close_to_brute_force_on_maps(obs_model) -> None:  # type: ignore[no-untyped-def]
    """The decomposition vs joint Monte Carlo with line of sight, on the open grid's cases.

    `test_semantic_eig.test_approximation_close_to_brute_force` draw for draw (6×6, N =
    3..7, 0..2 known, dense occupancy, H = 4, R = 1), plus random walls that leave the known
    candidates and the paths free: walls hold nothing (p = 0) and hide the diagonal cells
    behind a corner. Measured on this set: mean relative gap 5.7 %, max 12.2 %, correlation
    0.990 over 24 paths, 3 of them with a free cell out of sight; the open grid's documented
    gap is mean ≈ 8 %, max ≈ 19 %, correlation ≈ 0.97, and the bounds are the same.
    """
    rel, approx_all, ref_all = [], [], []
    hidden_paths = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        n_total = int(rng.integers(3, 8))
        sem, q = _belief(obs_model, rng, n_total, int(rng.integers(0, 3)))
        p = rng.beta(0.6, 4, size=(6, 6))
        state = SemanticState.from_belief(sem, q)
        gain = SemanticGainModel.create(
            obs_model, state.attributes, state.targets, 4, np.random.default_rng(100 + seed)
        )
        paths = enumerate_paths((int(rng.integers(6)), int(rng.integers(6))), 4, (6, 6))
        picks = rng.choice(len(paths), 3, replace=False)
        chosen = [[(int(x), int(y)) for x, y in paths[i]] for i in picks]
        plan = _walls_around(np.random.default_rng(1000 + seed), (6, 6), state.cells, chosen)
        vis = visibility(plan, 1)
        p_map = p * plan.free
        for path in chosen:
            a = semantic_eig_path(gain, state, p_map, path, 1, 0.9, False, vis)
            r, _ = semantic_eig_reference(
                obs_model, state, p_map, path, 1, 0.9, 12000, rng, visibility=vis
            )
            approx_all.append(a)
            ref_all.append(r)
            rel.append(abs(a - r) / r)
            blind = look_counts(path, (6, 6), 1) * plan.free
            hidden_paths += bool((look_counts(path, (6, 6), 1, vis) != blind).any())
    rel_arr = np.array(rel)
    corr = float(np.corrcoef(approx_all, ref_all)[0, 1])
    print(
        f"\nsemantic EIG on maps, approx vs brute force: mean rel gap {rel_arr.mean():.1%}, "
        f"max {rel_arr.max():.1%}, corr {corr:.3f} over {len(rel)} paths "
        f"({hidden_paths} with a free cell out of sight)"
    )
    assert hidden_paths >= 2  # line of sight matters on this set
    assert rel_arr.mean() < 0.12
    assert rel_arr.max() < 0.30
    assert corr > 0.9


def test_reference_with_sight_images_only_visible_candidates(obs_model) -> None:  # type: ignore[no-untyped-def]
    """A lone candidate behind a wall: the joint Monte Carlo learns nothing about it."""
    free = np.ones((7, 7), dtype=bool)
    free[3, :] = False
    plan = FloorPlan(free)
    vis: Visibility = visibility(plan, 2)
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 4, obs_model.weight)
    dist = {f.name: np.full(f.k, 1.0 / f.k) for f in PAPER_VOCABULARY}
    sem.update((4, 3), dist, 0.5)
    state = SemanticState.from_belief(sem, {(4, 3): frozenset()})
    zero = np.zeros((7, 7))
    path = [(2, 3), (2, 4), (2, 3)]
    rng = np.random.default_rng(0)
    hidden, _ = semantic_eig_reference(
        obs_model, state, zero, path, 2, 0.9, 2000, rng, visibility=vis
    )
    seen, _ = semantic_eig_reference(obs_model, state, zero, path, 2, 0.9, 2000, rng)
    assert hidden == 0.0 and seen > 0.01


# -- the open plan is the open grid, bit for bit ---------------------------------------------------


@pytest.mark.parametrize(
    ("slope", "requery", "spec", "r", "ri"),
    [(0.0, False, "every", 1, 1), (0.6, True, "every", 2, 1), (0.0, False, "budget:k=1", 2, 2)],
)
def test_open_plan_scores_are_the_open_grids(
    obs_model, make_view, slope, requery, spec, r, ri
) -> None:  # type: ignore[no-untyped-def]
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = make_view(obs_model, 4, requery=requery, sensor=sensor, position=(1, 18))
    view = dataclasses.replace(
        view, blur=BlurConfig(distance_slope=slope), query_policy=make_query_policy(spec)
    )
    base = EIGPlanner().score_paths(view, np.random.default_rng(0))
    opened = EIGPlanner().score_paths(
        dataclasses.replace(view, floor_plan=FloorPlan.open(*view.shape)), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(opened.score, base.score)
    np.testing.assert_array_equal(opened.feasible, base.feasible)


def test_cached_window_gives_the_same_plan(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    plan = random_plan(rng, (12, 12), 0.3)
    view = map_view(obs_model, 3, plan, sensor=SensorConfig(radius=2))
    first = EIGPlanner().score_paths(view, np.random.default_rng(0))
    again = EIGPlanner().score_paths(view, np.random.default_rng(0))
    np.testing.assert_array_equal(first.score, again.score)
    np.testing.assert_array_equal(first.feasible, again.feasible)
