"""``eig-global``: the EIG planner plus macro-actions past the horizon (issue 28).

It is ``eig`` whenever no macro-action beats the local rate; it heads for a far candidate
whose sharp look is worth the trip, along a csgraph shortest path on a map with walls;
its macro-actions are valued by the exact references (`spatial_eig_exact`,
`semantic_eig_path`, both with line of sight); it moves only as the map allows, is
deterministic, refuses bad parameters in one line and runs in a study and in a team.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.cli import main
from vlmsearch.config import BlurConfig, SensorConfig, get_preset
from vlmsearch.episode import run_episode
from vlmsearch.errors import ConfigError
from vlmsearch.planning import (
    AgentView,
    EIGPlanner,
    GlobalEIGPlanner,
    SemanticState,
    make_planner,
    semantic_eig_path,
    spatial_eig_exact,
)
from vlmsearch.planning.macro import (
    MacroGoal,
    candidate_goals,
    cluster_goals,
    path_gains,
    pick_goals,
    stack_views,
    viewpoints,
)
from vlmsearch.planning.navigation import hops_from, shortest_path_tree
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.study.conditions import parse_condition
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.visibility import visibility

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)
PAPER_SENSOR = SensorConfig(p_detect=0.6)
PAPER_BLUR = BlurConfig(distance_slope=0.6)


def explored_view(  # type: ignore[no-untyped-def]
    model,
    shape: tuple[int, int],
    position: tuple[int, int],
    candidate: tuple[int, int] | None,
    *,
    plan: FloorPlan | None = None,
    p_rest: float = 1e-6,
    horizon: int = 5,
) -> AgentView:
    """Everything explored (p = `p_rest`); one ambiguous known candidate (flat answers),
    imaged once from a neighbouring cell, never from its own."""
    free = np.ones(shape, dtype=bool) if plan is None else plan.free
    prior = np.where(free, p_rest, 0.0)
    queried = {}
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 10, model.weight)
    if candidate is not None:
        prior[candidate] = 0.99
        flat = {f.name: np.full(f.k, 1.0 / f.k) for f in PAPER_VOCABULARY}
        sem.update(candidate, flat, 0.5)
        queried[candidate] = frozenset({(candidate[0] + 1, candidate[1])})
    return AgentView(
        position=position,
        shape=shape,
        step=100,
        spatial=SpatialBelief(shape, 10, 0.6, 0.02, prior=prior),
        semantic=sem,
        queried_from=queried,
        sensor=PAPER_SENSOR,
        observation_model=model,
        horizon=horizon,
        blur=PAPER_BLUR,
        floor_plan=plan,
    )


def door_plan() -> FloorPlan:
    """30 × 20: a wall at x = 10 with one door at y = 2."""
    free = np.ones((30, 20), dtype=bool)
    free[10, :] = False
    free[10, 2] = True
    return FloorPlan(free, name="door")


# -- reduces to eig ----------------------------------------------------------------------------


def test_is_eig_when_nothing_far_beats_the_local_rate(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Unexplored mass only within reach of the local search, nothing beyond: eig's move."""
    shape = (30, 30)
    view = explored_view(obs_model, shape, (15, 15), None)
    p = np.full(shape, 1e-6)
    p[13:20, 12:19] = 0.03  # worth looking at, all within H = 5 moves
    view = dataclasses.replace(view, spatial=SpatialBelief(shape, 10, 0.6, 0.02, prior=p))
    glob = GlobalEIGPlanner().plan(view, np.random.default_rng(0))
    local = EIGPlanner().plan(view, np.random.default_rng(0))
    assert glob.info["mode"] == 0.0
    assert glob.move == local.move and glob.path == local.path
    assert glob.info["score"] == local.info["score"]


@pytest.mark.parametrize("seed", range(6))
def test_local_mode_is_eigs_move(obs_model, make_view, seed: int) -> None:  # type: ignore[no-untyped-def]
    """On mid-episode beliefs: either the move is eig's, or a macro-action beat the local
    rate by the margin."""
    view = dataclasses.replace(make_view(obs_model, seed, shape=(24, 24)), blur=PAPER_BLUR)
    glob = GlobalEIGPlanner().plan(view, np.random.default_rng(0))
    local = EIGPlanner().plan(view, np.random.default_rng(0))
    if glob.info["mode"] == 0.0:
        assert glob.move == local.move and glob.path == local.path
    else:
        assert glob.info["rate_global"] > 1.25 * glob.info["rate_local"]


def test_default_eig_is_untouched(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    """Planning with eig-global leaves eig's own plans as they were (shared caches)."""
    view = make_view(obs_model, 3)
    before = EIGPlanner().plan(view, np.random.default_rng(0))
    GlobalEIGPlanner().plan(view, np.random.default_rng(0))
    after = EIGPlanner().plan(view, np.random.default_rng(0))
    assert before.move == after.move and before.info["score"] == after.info["score"]


# -- past the horizon --------------------------------------------------------------------------


def test_goes_for_a_far_ambiguous_candidate(obs_model) -> None:  # type: ignore[no-untyped-def]
    """One ambiguous candidate 15 cells away, nothing nearby: eig sees nothing worth a move;
    eig-global walks to the candidate's own cell for the sharp look."""
    shape = (40, 30)
    cand = (25, 15)
    pos = (10, 15)
    view = explored_view(obs_model, shape, pos, cand)
    local = EIGPlanner().plan(view, np.random.default_rng(0))
    assert local.info["score"] < 1e-3  # past eig's horizon
    planner = GlobalEIGPlanner()
    moves = 0
    while True:
        res = planner.plan(view, np.random.default_rng(0))
        if res.info["mode"] == 0.0:
            break
        assert res.info["goal_kind"] == 0.0 and (res.info["goal_x"], res.info["goal_y"]) == cand
        assert res.info["rate_global"] > 0.0
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])
        view = dataclasses.replace(view, position=pos)
        moves += 1
        assert moves < 30
    # followed to the end: the goal being followed keeps its macro-action within H
    assert pos == cand or max(abs(pos[0] - cand[0]), abs(pos[1] - cand[1])) <= 5
    assert moves >= 10


def test_macro_path_is_a_shortest_path_through_the_door(obs_model) -> None:  # type: ignore[no-untyped-def]
    plan = door_plan()
    cand, start = (15, 15), (5, 15)
    view = explored_view(obs_model, plan.shape, start, cand, plan=plan)
    hops = hops_from(plan, start)
    planner = GlobalEIGPlanner()
    res = planner.plan(view, np.random.default_rng(0))
    assert res.info["mode"] == 1.0 and res.info["goal_moves"] == hops[cand]
    path = shortest_path_tree(plan, start).path_to(cand)
    assert len(path) == hops[cand] > 5 + max(abs(cand[0] - start[0]), abs(cand[1] - start[1]))
    prev = start
    for c in map(tuple, path.tolist()):
        assert plan.can_move(prev, (c[0] - prev[0], c[1] - prev[1]))
        prev = c
    assert (
        prev == cand
        and res.path[0] == tuple(path[0])
        and res.move
        == (
            path[0][0] - start[0],
            path[0][1] - start[1],
        )
    )
    # each replanned step is one move closer along a shortest path
    pos, d = start, hops[cand]
    for _ in range(6):
        res = planner.plan(dataclasses.replace(view, position=pos), np.random.default_rng(0))
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])
        assert hops_from(plan, cand)[pos] == d - 1
        d -= 1


@pytest.mark.parametrize("seed", range(3))
def test_macro_values_are_the_exact_references(obs_model, seed: int) -> None:  # type: ignore[no-untyped-def]
    """path_gains = spatial_eig_exact and semantic_eig_path (line of sight, no blur)."""
    rng = np.random.default_rng(seed)
    free = rng.random((16, 14)) > 0.25
    plan0 = FloorPlan(free)
    start = plan0.nearest_free((8, 7))
    plan = plan0.reachable_from(start)
    sensor = SensorConfig()
    p = rng.beta(0.6, 4.0, size=plan.shape) * plan.free
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 12, obs_model.weight)
    cells = [tuple(int(v) for v in c) for c in plan.free_cells()[rng.choice(plan.n_free, 3, False)]]
    for c in cells:
        sem.update(c, {f.name: rng.dirichlet(np.ones(f.k) * 2.0) for f in PAPER_VOCABULARY}, 0.6)
    state = SemanticState.from_belief(sem, {c: frozenset({c}) for c in cells[:1]})
    gain = SemanticGainModel.create(
        obs_model, state.attributes, state.targets, 5, np.random.default_rng(0), n_samples=256
    )
    g_known, g_new = gain.tables(state, sensor.p_detect)
    vis = visibility(plan, 1)
    tree = shortest_path_tree(plan, start)
    goals = [tuple(int(v) for v in c) for c in plan.free_cells()[:: max(1, plan.n_free // 6)]]
    paths = [tree.path_to(g) for g in goals if np.isfinite(tree.hops[g]) and g != start]
    views = [viewpoints(vis, c, 1, u) for c, u in zip(state.cells, state.queried_from, strict=True)]
    i_sp, i_sem = path_gains(
        paths, p, vis, 1, 0.9, 0.02, state.cells, views, g_known, g_new, 1, None
    )
    for k, path in enumerate(paths):
        assert i_sp[k] == pytest.approx(spatial_eig_exact(p, path, 1, 0.9, 0.02, vis), abs=1e-9)
        ref = semantic_eig_path(gain, state, p, path, 1, 0.9, False, vis)
        assert i_sem[k] == pytest.approx(ref, abs=1e-9)
    # the viewpoints stacked once (what the planner passes while they do not change): the
    # same values and the same candidate goals, bit for bit
    stacked = stack_views(views)
    same = path_gains(paths, p, vis, 1, 0.9, 0.02, state.cells, stacked, g_known, g_new, 1, None)
    assert np.array_equal(same[0], i_sp) and np.array_equal(same[1], i_sem)
    look = np.stack([g_known[:, 1], g_known[:, 1]], axis=1)
    assert candidate_goals(state.cells, stacked, look, tree) == candidate_goals(
        state.cells, views, look, tree
    )
    assert stack_views([]).owners.size == 0 and not stacked.vps.flags.writeable


def test_planner_reuses_the_stacked_viewpoints_until_an_answer_changes_them(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Between answers the plan reuses one `StackedViews`; a new used cell rebuilds it, and
    every plan equals a fresh planner's."""
    cand, start = (16, 16), (2, 2)
    view = explored_view(obs_model, (20, 20), start, cand)
    planner = GlobalEIGPlanner()
    a = planner.plan(view, np.random.default_rng(0))
    first = planner._stack
    b = planner.plan(dataclasses.replace(view, position=(3, 3)), np.random.default_rng(0))
    assert first is not None and planner._stack is first  # nothing changed: reused
    used = dataclasses.replace(view, position=(3, 3), queried_from={cand: frozenset({(15, 15)})})
    c = planner.plan(used, np.random.default_rng(0))
    assert planner._stack is not first  # a used set changed: rebuilt
    for got, v in ((a, view), (b, dataclasses.replace(view, position=(3, 3))), (c, used)):
        fresh = GlobalEIGPlanner().plan(v, np.random.default_rng(0))
        assert (got.move, got.path) == (fresh.move, fresh.path)


@pytest.mark.parametrize("seed", range(4))
def test_cluster_goals_equal_a_brute_force_reference(seed: int) -> None:
    """Entry = the cluster's cell first in BFS order; centre = its cell nearest the
    value-weighted centroid, ties x-major; both carry the cluster's value mass."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    plan = FloorPlan(rng.random((18, 15)) > 0.2)
    start = plan.nearest_free((9, 7))
    tree = shortest_path_tree(plan, start)
    value = np.where(plan.free, rng.integers(0, 4, plan.shape) / 4.0, 0.0)
    uncertain = plan.free & (rng.random(plan.shape) < 0.5) & (value > 0)
    got = [(g.cell, g.kind, g.proxy) for g in cluster_goals(value, uncertain, tree)]
    reach = uncertain & np.isfinite(tree.hops)
    labels, n = ndimage.label(reach, structure=np.ones((3, 3), dtype=bool))
    want = []
    for lb in range(1, n + 1):
        cells = [
            (x, y) for x in range(plan.shape[0]) for y in range(plan.shape[1]) if labels[x, y] == lb
        ]  # x-major
        mass = sum(float(value[c]) for c in cells)
        cx = sum(float(value[c]) * c[0] for c in cells) / mass
        cy = sum(float(value[c]) * c[1] for c in cells) / mass
        entry = min(cells, key=lambda c: int(tree.rank[c[0] * plan.shape[1] + c[1]]))
        centre = min(cells, key=lambda c: (c[0] - cx) ** 2 + (c[1] - cy) ** 2)
        want.append((entry, "frontier", pytest.approx(mass)))
        if centre != entry:
            want.append((centre, "region", pytest.approx(mass)))
    assert n > 1 and got == want


@pytest.mark.parametrize("seed", range(6))
def test_cluster_goals_limit_gives_pick_goals_the_same_choice(seed: int) -> None:
    """`limit` only drops cluster goals `pick_goals` would not choose (keep included)."""
    rng = np.random.default_rng(seed)
    plan = FloorPlan(rng.random((30, 24)) > 0.15)
    start = plan.nearest_free((15, 12))
    tree = shortest_path_tree(plan, start)
    value = np.where(plan.free, rng.random(plan.shape), 0.0)
    uncertain = plan.free & (rng.random(plan.shape) < 0.3)
    full = cluster_goals(value, uncertain, tree)
    cells = [g.cell for g in full]
    keep = cells[int(rng.integers(len(cells)))] if seed % 2 else None
    free = [tuple(int(v) for v in c) for c in plan.free_cells()]
    cands = [
        MacroGoal(free[int(i)], "candidate", float(rng.random()))
        for i in rng.choice(len(free), 5, replace=False)
    ]
    for k, min_moves in ((1, 0), (4, 3), (8, 5), (16, 2)):
        cut = cluster_goals(value, uncertain, tree, (k, min_moves, keep))
        assert len(cut) <= k + 1 and all(g in full for g in cut)
        for pool in (cands, []):
            want = pick_goals(pool, full, tree, k, min_moves, keep)
            assert len(want) <= k  # the budget holds with a kept goal (k = 1 once listed 80)
            assert pick_goals(pool, cut, tree, k, min_moves, keep) == want


def test_semantic_gains_are_reused_until_an_answer_changes_them(obs_model) -> None:  # type: ignore[no-untyped-def]
    """`gains_by_answers` memoizes its last state (read-only tables, the same numbers)."""
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 10, obs_model.weight)
    rng = np.random.default_rng(3)
    for c in ((1, 2), (4, 4)):
        sem.update(c, {f.name: rng.dirichlet(np.ones(f.k)) for f in PAPER_VOCABULARY}, 0.6)
    gain = SemanticGainModel.create(
        obs_model,
        sem.described_attributes,
        sem.described_targets,
        4,
        np.random.default_rng(0),
        n_samples=128,
    )
    first = gain.gains_by_answers(SemanticState.from_belief(sem))
    again = gain.gains_by_answers(SemanticState.from_belief(sem))
    assert again[0] is first[0] and not first[0].flags.writeable
    fresh = gain._gains_by_answers(SemanticState.from_belief(sem))
    np.testing.assert_array_equal(first[0], fresh[0])
    np.testing.assert_array_equal(first[1], fresh[1])
    sem.update((1, 2), {f.name: rng.dirichlet(np.ones(f.k)) for f in PAPER_VOCABULARY}, 0.6)
    changed = gain.gains_by_answers(SemanticState.from_belief(sem))
    assert changed[0] is not first[0]
    np.testing.assert_array_equal(
        changed[0], gain._gains_by_answers(SemanticState.from_belief(sem))[0]
    )


# -- always feasible, deterministic -----------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_moves_are_feasible_on_random_maps(obs_model, seed: int) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    plan0 = FloorPlan(rng.random((22, 18)) > 0.3)
    pos = plan0.nearest_free((11, 9))
    plan = plan0.reachable_from(pos)
    cand = tuple(int(v) for v in plan.free_cells()[-1])
    view = explored_view(obs_model, plan.shape, pos, cand, plan=plan, p_rest=0.02, horizon=3)
    planner = GlobalEIGPlanner(goals=4)
    vis = visibility(plan, 1)
    for step in range(20):
        view = dataclasses.replace(view, position=pos, step=step)
        res = planner.plan(view, np.random.default_rng(step))
        assert res.move != (0, 0) and plan.can_move(pos, res.move)
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])
        cells = vis.cells(pos)
        view.spatial.update(cells, np.zeros(len(cells), dtype=bool))


def test_deterministic(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = dataclasses.replace(make_view(obs_model, 7, shape=(30, 30)), blur=PAPER_BLUR)
    """Same view and seed, same plan (the answer draws are the planner's common random
    numbers, drawn from its rng once, as eig's); same episode seed, same trajectory."""
    a = GlobalEIGPlanner().plan(view, np.random.default_rng(1))
    b = GlobalEIGPlanner().plan(view, np.random.default_rng(1))
    strip = lambda r: {k: v for k, v in r.info.items() if k != "plan_ms"}  # noqa: E731
    assert a.move == b.move and a.path == b.path and strip(a) == strip(b)
    preset = get_preset("quick").with_overrides(search={"t_max": 40})
    runs = [run_episode(preset, "eig-global", {}, 5, record_trace=True) for _ in range(2)]
    assert [s.position for s in runs[0].trace or ()] == [s.position for s in runs[1].trace or ()]
    assert runs[0].steps == runs[1].steps


def test_no_goal_falls_back_to_local(obs_model) -> None:  # type: ignore[no-untyped-def]
    """A free region smaller than the horizon: no goal past it; eig's move, said in info."""
    free = np.zeros((12, 12), dtype=bool)
    free[4:7, 4:7] = True
    plan = FloorPlan(free)
    view = explored_view(obs_model, plan.shape, (5, 5), None, plan=plan, p_rest=0.03)
    res = GlobalEIGPlanner().plan(view, np.random.default_rng(0))
    assert res.info["global_goals"] == 0.0 and res.info["mode"] == 0.0
    assert res.move == EIGPlanner().plan(view, np.random.default_rng(0)).move


# -- bad input, registry, studies, teams -------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [{"goals": 0}, {"goals": -2}, {"goals": 1.5}, {"goals": True}, {"goals": 65},
     {"margin": -0.1}, {"margin": float("nan")}, {"alpha": 0, "beta": 0}, {"alpha": -1}],
)  # fmt: skip
def test_bad_parameters(params) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError):
        make_planner("eig-global", **params)


def test_condition_key_label_params() -> None:
    c = parse_condition("eig-global")
    assert (c.key, c.label) == ("eig-global-0.5-0.5", "EIG-Global (.5,.5)")
    c = parse_condition("eig-global:0.25:0.75:goals=4")
    assert c.key == "eig-global-0.25-0.75-goals=4" and c.label == "EIG-Global (.25,.75, goals=4)"
    assert c.planner_params() == {
        "alpha": 0.25,
        "beta": 0.75,
        "goals": 4,
        "margin": 0.25,
        "horizon": None,
        "semantic_samples": 2048,
    }
    with pytest.raises(ConfigError):
        parse_condition("eig-global:goals=0")


def test_cli_bad_goal_budget_exits_2(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["episode", "--planner", "eig-global:goals=0", "--preset", "quick"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vlmsearch: error:") and len(err.splitlines()) == 1


def test_a_map_without_a_goal_past_the_horizon_exits_2(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A 5x3 room: every free cell within H = 5 moves, so no macro-action is ever possible."""
    room = tmp_path / "room.txt"
    room.write_text("#######\n#.....#\n#.....#\n#.....#\n#######\n")
    args = [
        "--set",
        f"world.map={room}",
        "--set",
        "world.n_candidates=1",
        "--set",
        "search.t_max=5",
    ]
    assert main(["episode", "--planner", "eig-global", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no goal is reachable" in err
    assert (
        main(
            [
                "study",
                "search",
                "--conditions",
                "eig-global",
                "--trials",
                "1",
                "--out",
                str(tmp_path / "s"),
                *args,
            ]
        )
        == 2
    )
    assert "no goal is reachable" in capsys.readouterr().err
    assert not (tmp_path / "s" / "config.json").exists()
    assert main(["episode", "--planner", "eig", *args]) == 0  # eig plans there


def test_runs_in_a_study(tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["study", "search", "--preset", "quick", "--set", "trials=1", "--set",
            "search.t_max=30", "--conditions", "eig-global", "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert main(args) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert set(trials["condition"]) == {"eig-global-0.5-0.5"} and len(trials) == 1


@pytest.mark.parametrize("planning", ["coordinated", "independent"])
def test_runs_in_a_team(planning: str) -> None:
    preset = get_preset("quick").with_overrides(
        team={"robots": 2, "planning": planning}, search={"t_max": 15}
    )
    res = run_episode(preset, "eig-global", {}, 3)
    assert res.robots == 2 and res.steps <= 15
