"""The planners other than `eig` on a known floor plan (issue 27): walls, line of sight, motion.

Every planner reads the map from `AgentView.floor_plan`. On small random maps (one connected
free region, `FloorPlan.reachable_from`) and many starts: the move is always one the map
allows; coverage's first sweep images every free cell; frontier sees the whole region;
frontier and greedy reach their goals along shortest paths; and the open plan given
explicitly plans exactly as ``floor_plan=None`` (same moves, same random draws).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import SensorConfig
from vlmsearch.planning import AgentView, make_planner
from vlmsearch.planning.baselines import complete_route, map_lane_waypoints
from vlmsearch.planning.coordinated import Claims, plan_team, team_planner
from vlmsearch.planning.frontier import frontier_cells, unused_viewpoints
from vlmsearch.planning.navigation import hops_from, step_towards, walk
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import parse_text_map
from vlmsearch.world.visibility import visibility

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)
N_TOTAL = 4

ROOMS = parse_text_map(
    "\n".join(
        [
            "##############",
            "#.....#......#",
            "#.....#......#",
            "#.....####.###",
            "#............#",
            "#.....#......#",
            "###.###......#",
            "#.....#......#",
            "#.....#......#",
            "##############",
        ]
    ),
    "rooms",
)


def random_map(seed: int, shape: tuple[int, int] = (13, 11), density: float = 0.3) -> FloorPlan:
    """Random walls; the free region of the free cell nearest the centre (connected)."""
    rng = np.random.default_rng(seed)
    free = rng.random(shape) > density
    plan = FloorPlan(free, name=f"random{seed}")
    start = plan.nearest_free((shape[0] // 2, shape[1] // 2))
    return plan.reachable_from(start)


MAPS = [ROOMS, *(random_map(s) for s in range(4)), random_map(9, (9, 16), 0.4)]


def starts(plan: FloorPlan, n: int, seed: int = 0) -> list[tuple[int, int]]:
    cells = plan.free_cells()
    pick = np.random.default_rng(seed).choice(len(cells), size=min(n, len(cells)), replace=False)
    return [(int(cells[k][0]), int(cells[k][1])) for k in sorted(pick)]


def view_on(
    plan: FloorPlan | None,
    position: tuple[int, int],
    model: SemanticObservationModel,
    *,
    shape: tuple[int, int] | None = None,
    sensor: SensorConfig | None = None,
) -> AgentView:
    """A fresh view on `plan` (walls certainly empty in the prior), or the open grid."""
    shape = plan.shape if plan is not None else shape
    assert shape is not None
    sensor = sensor if sensor is not None else SensorConfig()
    prior = None
    if plan is not None and not plan.is_open:
        prior = np.where(plan.free, min(N_TOTAL / plan.n_free, 0.5), 0.0)
    return AgentView(
        position=position,
        shape=shape,
        step=0,
        spatial=SpatialBelief(shape, N_TOTAL, sensor.p_detect, sensor.p_false_alarm, prior=prior),
        semantic=SemanticBelief(PAPER_VOCABULARY, DESC, N_TOTAL, model.weight),
        queried_from={},
        sensor=sensor,
        observation_model=model,
        horizon=3,
        floor_plan=plan,
    )


def run(
    name: str,
    view: AgentView,
    steps: int,
    seed: int = 0,
    *,
    stop: Callable[[np.ndarray], bool] | None = None,
    **params: object,
) -> tuple[list[tuple[int, int]], np.ndarray, int]:
    """Drive planner `name` from `view` with a fake belief update (nothing ever detected);
    return the positions visited, the cells in view of them, and the steps taken."""
    planner = make_planner(name, **params)
    planner.reset()
    rng = np.random.default_rng(seed)
    plan = view.known_map
    vis = visibility(plan, view.sensor.radius)
    seen = np.zeros(view.shape, dtype=bool)
    pos = view.position
    visited = [pos]
    for step in range(steps):
        cells = vis.cells(pos)
        seen[cells[:, 0], cells[:, 1]] = True
        if stop is not None and stop(seen):
            return visited, seen, step
        view.spatial.update(cells, np.zeros(len(cells), dtype=bool))
        move = planner.plan(dataclasses.replace(view, position=pos, step=step), rng).move
        assert plan.can_move(pos, move), (name, plan.name, pos, move)
        pos = (pos[0] + move[0], pos[1] + move[1])
        visited.append(pos)
    cells = vis.cells(pos)
    seen[cells[:, 0], cells[:, 1]] = True
    return visited, seen, steps


# -- navigation --------------------------------------------------------------------------


@pytest.mark.parametrize("plan", MAPS, ids=lambda p: p.name)
def test_step_towards_walks_a_shortest_path_to_every_goal(plan: FloorPlan) -> None:
    for a in starts(plan, 6):
        for b in starts(plan, 6, seed=1):
            hops = hops_from(plan, b)
            path = walk(plan, a, b)
            assert len(path) == hops[a]  # one move fewer left at every step
            prev = a
            for c in path:
                assert plan.can_move(prev, (c[0] - prev[0], c[1] - prev[1]))
                prev = c
            assert prev == b
            assert step_towards(plan, b, b) == (0, 0)


def test_step_towards_goes_round_a_wall() -> None:
    # from the left room to the right one: through the door row y = 5 (row 4 from the top)
    plan = ROOMS
    a, b = (2, 7), (10, 7)
    path = walk(plan, a, b)
    assert len(path) > abs(b[0] - a[0])  # the straight line is walled off
    assert all(plan.is_free(c) for c in path)
    assert (6, 5) in path  # the only gap in the wall x = 6 on the way
    again = walk(plan, a, b)
    assert path == again  # deterministic tie-breaks


# -- every planner: feasible moves only ----------------------------------------------------


@pytest.mark.parametrize("name", ["random", "coverage", "frontier", "greedy"])
@pytest.mark.parametrize("plan", MAPS, ids=lambda p: p.name)
def test_every_move_is_feasible(name: str, plan: FloorPlan, obs_model) -> None:  # type: ignore[no-untyped-def]
    for k, s in enumerate(starts(plan, 5)):
        run(name, view_on(plan, s, obs_model), 40, seed=k)  # `run` asserts can_move


def test_pouct_moves_are_feasible_on_a_map(obs_model) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    for plan in MAPS[:3]:
        for k, s in enumerate(starts(plan, 3)):
            run("pouct", view_on(plan, s, obs_model), 6, seed=k, num_sims=30, max_depth=3)


def test_a_boxed_in_robot_waits(obs_model) -> None:  # type: ignore[no-untyped-def]
    free = np.zeros((5, 5), dtype=bool)
    free[2, 2] = True
    free[0, 0] = True  # another free cell, out of reach
    plan = FloorPlan(free, name="box")
    for name in ["random", "coverage", "frontier", "greedy"]:
        res = make_planner(name).plan(view_on(plan, (2, 2), obs_model), np.random.default_rng(0))
        assert res.move == (0, 0), name


# -- coverage --------------------------------------------------------------------------------


@pytest.mark.parametrize("plan", MAPS, ids=lambda p: p.name)
def test_coverage_first_sweep_images_every_free_cell(plan: FloorPlan, obs_model) -> None:  # type: ignore[no-untyped-def]
    sensor = SensorConfig(radius=1)
    vis = visibility(plan, sensor.radius)
    for s in starts(plan, 4):
        view = view_on(plan, s, obs_model, sensor=sensor)
        planner = make_planner("coverage")
        planner.plan(view, np.random.default_rng(0))
        route = list(planner._route)  # the first sweep's waypoints
        visited, _, _ = run("coverage", view_on(plan, s, obs_model, sensor=sensor), 6 * plan.n_free)
        # the first sweep: up to the last waypoint
        last = max(visited.index(w) for w in route)  # every waypoint is stood on
        sweep = np.asarray(visited[: last + 1])
        imaged = np.zeros(plan.shape, dtype=bool)
        for c in sweep:
            cells = vis.cells(tuple(c))
            imaged[cells[:, 0], cells[:, 1]] = True
        assert (imaged == plan.free).all(), (plan.name, s)
        assert last <= 2 * plan.n_free  # a sweep, not a wander (measured: 0.65-1.2 n_free)


def test_coverage_lanes_follow_the_free_runs() -> None:
    region = np.ones((7, 9), dtype=bool)
    region[1, 3:5] = False  # lane x = 1 is cut in two runs: y 0..2 and 5..8
    pts = map_lane_waypoints(region, 3)
    lane1 = [p for p in pts if p[0] == 1]
    assert lane1 == [(1, 1), (1, 6), (1, 7)]  # run 0..2 shrinks to its middle; 5..8 by one
    lane4 = [p for p in pts if p[0] == 4]
    assert lane4 == [(4, 7), (4, 1)]  # the second lane runs back down
    # open grid: the same turning points as the open-grid lawnmower
    from vlmsearch.planning.baselines import lawnmower_waypoints

    assert map_lane_waypoints(np.ones((10, 8), dtype=bool), 3) == lawnmower_waypoints((10, 8), 3)


def test_coverage_route_completion_reaches_a_hidden_alcove() -> None:
    plan = parse_text_map(
        "\n".join(
            [
                "#########",
                "#.......#",
                "#.#####.#",
                "#.#...#.#",
                "#.#.#.#.#",
                "#...#...#",
                "#########",
            ]
        ),
        "alcove",
    )
    vis = visibility(plan, 1)
    start = (1, 1)
    route = complete_route(plan, start, map_lane_waypoints(plan.component_of(start), 3), vis, 1)
    cells = [start]
    for a, b in zip([start, *route][:-1], route, strict=True):
        cells.extend(walk(plan, a, b))
    imaged = np.zeros(plan.shape, dtype=bool)
    for c in cells:
        got = vis.cells(c)
        imaged[got[:, 0], got[:, 1]] = True
    assert (imaged == plan.free).all()


def test_coverage_sweeps_back_and_forth_forever(obs_model) -> None:  # type: ignore[no-untyped-def]
    visited, _, _ = run("coverage", view_on(ROOMS, (1, 1), obs_model), 600)
    assert len(set(visited[300:])) > 20  # still sweeping, not stalled on a cell


# -- frontier and greedy --------------------------------------------------------------------


def test_frontier_cells_on_a_map_are_free() -> None:
    free = np.ones((6, 5), dtype=bool)
    free[3, :] = False
    seen = np.zeros_like(free)
    seen[:3, :] = True
    front = frontier_cells(seen, free)
    assert not front[3].any()  # a wall is never a frontier
    assert not front[4].any()  # behind the wall: not next to anything seen
    seen[2, 2] = False
    assert frontier_cells(seen, free)[2, 2]


@pytest.mark.parametrize("plan", MAPS, ids=lambda p: p.name)
def test_frontier_sees_every_free_cell(plan: FloorPlan, obs_model) -> None:  # type: ignore[no-untyped-def]
    for s in starts(plan, 4):
        view = view_on(plan, s, obs_model)

        def done(seen: np.ndarray) -> bool:
            return bool((seen | ~plan.free).all())

        _, seen, steps = run("frontier", view, 3 * plan.n_free, stop=done)
        assert (seen == plan.free).all(), (plan.name, s, steps)


def test_frontier_walks_to_its_goal_one_move_closer_each_step(obs_model) -> None:  # type: ignore[no-untyped-def]
    plan = ROOMS
    planner = make_planner("frontier")
    pos = (2, 1)
    view = view_on(plan, pos, obs_model)
    rng = np.random.default_rng(0)
    last: tuple[tuple[int, int], float] | None = None
    for step in range(40):
        res = planner.plan(dataclasses.replace(view, position=pos, step=step), rng)
        goal = (int(res.info["goal_x"]), int(res.info["goal_y"]))
        left = float(hops_from(plan, goal)[pos])
        assert np.isfinite(left) and plan.is_free(goal)
        if last is not None and last[0] == goal:
            assert left == last[1] - 1  # a shortest path: one move fewer every step
        last = (goal, left)
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])


def test_unused_viewpoints_see_the_candidate(obs_model) -> None:  # type: ignore[no-untyped-def]
    plan = ROOMS
    view = view_on(plan, (2, 2), obs_model)
    vis = visibility(plan, view.sensor.radius)
    cand = (7, 1)  # just behind the wall x = 6: the left room cannot image it
    vps = unused_viewpoints(view, cand)
    assert vps and all(vis.images(v, cand, 1) for v in vps)
    assert all(v[0] >= 7 for v in vps)
    open_view = view_on(None, (2, 2), obs_model, shape=plan.shape)
    assert len(unused_viewpoints(open_view, cand)) > len(vps)


def test_greedy_goes_round_the_wall_to_the_mass(obs_model) -> None:  # type: ignore[no-untyped-def]
    plan = ROOMS
    p = np.where(plan.free, 1e-4, 0.0)
    p[10, 7] = 0.5  # all the mass in the lower right room
    pos = (2, 7)
    view = dataclasses.replace(
        view_on(plan, pos, obs_model),
        spatial=SpatialBelief(plan.shape, N_TOTAL, 0.9, 0.02, prior=p),
    )
    planner = make_planner("greedy")
    rng = np.random.default_rng(0)
    need = int(hops_from(plan, (10, 7))[pos])
    for step in range(need):
        res = planner.plan(dataclasses.replace(view, position=pos, step=step), rng)
        assert (res.info["goal_x"], res.info["goal_y"]) == (10, 7)
        assert plan.can_move(pos, res.move)
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])
    assert pos == (10, 7)  # reached in the number of moves of a shortest path


def test_greedy_ignores_mass_out_of_reach(obs_model) -> None:  # type: ignore[no-untyped-def]
    free = np.ones((8, 6), dtype=bool)
    free[4, :] = False  # two sealed halves
    plan = FloorPlan(free, name="halves")
    p = np.where(free, 1e-4, 0.0)
    p[6, 3] = 0.9  # in the other half
    p[0, 0] = 0.01
    view = dataclasses.replace(
        view_on(plan, (2, 3), obs_model),
        spatial=SpatialBelief(plan.shape, N_TOTAL, 0.9, 0.02, prior=p),
    )
    res = make_planner("greedy").plan(view, np.random.default_rng(0))
    assert (res.info["goal_x"], res.info["goal_y"]) == (0, 0)


# -- pouct's model on a map ---------------------------------------------------------------


def test_pouct_domain_senses_through_the_visibility_table(obs_model) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    from vlmsearch.planning.pouct_domain import SearchDomain

    plan = ROOMS
    view = view_on(plan, (5, 2), obs_model, sensor=SensorConfig(radius=2))
    dom = SearchDomain(view, np.random.default_rng(0), 0.5, 0.5)
    vis = visibility(plan, 2)
    h = plan.shape[1]
    assert [m.delta for m in dom.moves((5, 2))] == list(plan.feasible_moves((5, 2)))
    for _ in range(50):
        s = dom.sample_root()
        for flat in s.truth.objects:
            assert plan.free[flat // h, flat % h]  # objects only on free cells
        for a in dom.moves(s.pos):
            nxt = dom.step(s, a)
            for flat in nxt.sp:
                assert vis.sees(nxt.pos, (flat // h, flat % h))  # sensed: in view only


# -- coordinated teams ----------------------------------------------------------------------


def test_claims_on_a_map_count_only_cells_in_view() -> None:
    plan = ROOMS
    claims = Claims(plan.shape, 1, plan=plan)
    claims.add_path([(5, 1), (5, 2)])
    vis = visibility(plan, 1)
    want = np.zeros(plan.shape, dtype=np.int64)
    for c in [(5, 1), (5, 2)]:
        got = vis.cells(c)
        want[got[:, 0], got[:, 1]] += 1
    assert (claims.looks == want).all()
    assert claims.looks[6, :].sum() == 0 and claims.looks[7, 1] == 0  # the wall, behind it
    open_claims = Claims(plan.shape, 1)
    open_claims.add_path([(5, 1), (5, 2)])
    assert open_claims.looks[7, 1] == 0 and open_claims.looks[6, 1] == 2


@pytest.mark.parametrize("name", ["random", "coverage", "frontier", "greedy"])
def test_team_moves_stay_feasible_on_a_map(name: str, obs_model) -> None:  # type: ignore[no-untyped-def]
    plan = MAPS[1]
    cells = starts(plan, 3, seed=5)
    planners = [team_planner(make_planner(name)) for _ in cells]
    rng = np.random.default_rng(0)
    positions = list(cells)
    base = view_on(plan, positions[0], obs_model)
    for step in range(25):
        views = [dataclasses.replace(base, position=p, step=step) for p in positions]
        res = plan_team(planners, views, rng)
        for i, r in enumerate(res):
            assert r is not None
            assert r.move == (0, 0) or plan.can_move(positions[i], r.move)
            positions[i] = (positions[i][0] + r.move[0], positions[i][1] + r.move[1])
        assert len(set(positions)) == len(positions)


# -- the open plan given explicitly is today's planner, bit for bit -----------------------------


def _trajectory(name: str, plan: FloorPlan | None, model, **params: object):  # type: ignore[no-untyped-def]
    shape = (12, 9)
    view = view_on(plan, (3, 4), model, shape=shape)
    view.semantic.update((5, 5), {f.name: np.full(f.k, 1.0 / f.k) for f in PAPER_VOCABULARY}, 0.5)
    planner = make_planner(name, **params)
    planner.reset()
    rng = np.random.default_rng(11)
    pos = view.position
    out = []
    fp = visibility(FloorPlan.open(*shape), 1)
    for step in range(25):
        cells = fp.cells(pos)
        view.spatial.update(cells, np.zeros(len(cells), dtype=bool))
        res = planner.plan(dataclasses.replace(view, position=pos, step=step), rng)
        out.append((res.move, res.path, sorted(res.info.items())))
        pos = (pos[0] + res.move[0], pos[1] + res.move[1])
    return out, rng.random()


@pytest.mark.parametrize(
    ("name", "params"),
    [("random", {}), ("coverage", {}), ("frontier", {}), ("greedy", {})],
)
def test_open_plan_is_the_open_grid_bit_for_bit(name: str, params: dict, obs_model) -> None:  # type: ignore[no-untyped-def, type-arg]
    none = _trajectory(name, None, obs_model, **params)
    given = _trajectory(name, FloorPlan.open(12, 9), obs_model, **params)
    assert none == given  # same moves, infos and the stream left in the same state


def test_open_plan_pouct_bit_for_bit(obs_model) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    kw = {"num_sims": 40, "max_depth": 3}
    a = _trajectory("pouct", None, obs_model, **kw)
    b = _trajectory("pouct", FloorPlan.open(12, 9), obs_model, **kw)
    assert a[0] == b[0] and a[1] == b[1]


def test_open_plan_team_bit_for_bit(obs_model) -> None:  # type: ignore[no-untyped-def]
    def team(plan: FloorPlan | None):  # type: ignore[no-untyped-def]
        shape = (12, 9)
        planners = [team_planner(make_planner("eig", horizon=2)) for _ in range(2)]
        for p in planners:
            p.reset()
        positions = [(2, 2), (8, 6)]
        base = view_on(plan, positions[0], obs_model, shape=shape)
        base = dataclasses.replace(base, horizon=2)
        rng = np.random.default_rng(3)
        out = []
        for step in range(6):
            views = [dataclasses.replace(base, position=p, step=step) for p in positions]
            res = plan_team(planners, views, rng)
            out.append([(r.move, r.path) for r in res if r is not None])
            positions = [
                (p[0] + r.move[0], p[1] + r.move[1])
                for p, r in zip(positions, res, strict=True)
                if r
            ]
        return out, rng.random()

    assert team(None) == team(FloorPlan.open(12, 9))


# -- a real episode on a built-in map (the world refuses any infeasible move) -----------------


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("random", {}),
        ("coverage", {}),
        ("frontier", {}),
        ("greedy", {}),
        ("pouct", {"num_sims": 15}),
    ],
)
def test_an_episode_on_a_map(name: str, params: dict) -> None:  # type: ignore[type-arg]
    if name == "pouct":
        pytest.importorskip("pomdp_py")
    from vlmsearch import run_episode
    from vlmsearch.config import get_preset
    from vlmsearch.world.layout import world_layout

    preset = get_preset("quick").with_overrides(
        world={"map": "builtin:apartment"}, search={"t_max": 40}
    )
    plan = world_layout(preset).plan
    res = run_episode(preset, name, params, seed=1, record_trace=True)
    assert res.trace is not None and res.steps > 0
    cells = [tuple(int(v) for v in s.position) for s in res.trace]
    assert all(plan.is_free(c) for c in cells)
    for a, b in itertools.pairwise(cells):
        assert a == b or plan.can_move(a, (b[0] - a[0], b[1] - a[1]))
    assert len(set(cells)) > 10  # it searched, not stalled


@pytest.mark.parametrize("world", [{"map": "builtin:apartment"}, {}], ids=["map", "open"])
@pytest.mark.parametrize("name", ["coverage", "frontier", "greedy", "random"])
def test_a_team_episode_waits_instead_of_colliding(name: str, world: dict) -> None:  # type: ignore[type-arg]
    """Three robots plan alone; a move into a teammate's next cell becomes a wait, which
    the world accepts (a wait is always feasible), on a map and on the open grid."""
    from vlmsearch import run_episode
    from vlmsearch.config import get_preset

    preset = get_preset("quick").with_overrides(
        world=world, search={"t_max": 40}, team={"robots": 3}
    )
    res = run_episode(preset, name, {}, seed=0)
    assert res.steps > 0
