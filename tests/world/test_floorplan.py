"""world.floorplan: the motion rule (move_table), the move graph, regions, nearest_free,
identity (digest) and the metric frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from vlmsearch.errors import MapError
from vlmsearch.world.actions import MOVES
from vlmsearch.world.floorplan import FloorPlan, open_plan
from vlmsearch.world.maps import parse_text_map

SQRT2 = math.sqrt(2.0)


def _plan(picture: str) -> FloorPlan:
    return parse_text_map(picture.strip() + "\n", "t")


def _brute_move(free: np.ndarray, cell: tuple[int, int], move: tuple[int, int]) -> bool:
    """The motion rule read literally, one move at a time."""
    w, h = free.shape

    def ok(x: int, y: int) -> bool:
        return 0 <= x < w and 0 <= y < h and bool(free[x, y])

    (x, y), (dx, dy) = cell, move
    if not (ok(x, y) and ok(x + dx, y + dy)):
        return False
    return not (dx and dy) or ok(x + dx, y) or ok(x, y + dy)


def test_move_table_walls_off_map_and_corner_squeeze() -> None:
    plan = _plan(
        """
..#
.#.
...
"""
    )  # y = 2 is the top row
    m = {mv: i for i, mv in enumerate(MOVES)}
    assert not plan.can_move((0, 1), (1, 0))  # into the wall at (1, 1)
    assert not plan.can_move((0, 0), (-1, 0)) and not plan.can_move((0, 0), (0, -1))  # off
    # (1, 2) -> (2, 1): beside it (2, 2) and (1, 1) are both walls: no squeeze
    assert not plan.can_move((1, 2), (1, -1)) and not plan.can_move((2, 1), (-1, 1))
    # (0, 1) -> (1, 2): beside it (1, 1) wall but (0, 2) free: allowed
    assert plan.can_move((0, 1), (1, 1)) and plan.can_move((1, 2), (-1, -1))
    assert not plan.move_table[1, 1].any()  # from a wall, nothing
    assert plan.move_table[0, 0, m[(1, 0)]] and not plan.move_table[0, 0, m[(1, 1)]]
    assert plan.feasible_moves((5, 5)) == () and not plan.can_move((0, 0), (2, 0))
    assert plan.move_table.shape == (3, 3, len(MOVES)) and not plan.move_table.flags.writeable


@pytest.mark.parametrize("seed", range(5))
def test_move_table_is_the_rule_on_random_maps(seed: int) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((9, 7)) > 0.35
    plan = FloorPlan(free)
    for x in range(9):
        for y in range(7):
            for i, mv in enumerate(MOVES):
                assert plan.move_table[x, y, i] == _brute_move(free, (x, y), mv), (x, y, mv)
            assert plan.feasible_moves((x, y)) == tuple(
                mv for mv in MOVES if _brute_move(free, (x, y), mv)
            )


def test_open_grid_moves() -> None:
    plan = open_plan((5, 4))
    assert plan.is_open and plan.n_free == 20 and open_plan((5, 4)) is plan
    assert plan.move_table[1:-1, 1:-1].all()
    assert plan.move_table[0, 0].sum() == 3 and plan.move_table[2, 0].sum() == 5


def test_move_graph_shortest_paths() -> None:
    plan = FloorPlan.open(6, 4)
    dist = shortest_path(plan.move_graph, method="D", indices=[0])[0].reshape(6, 4)
    for x in range(6):
        for y in range(4):  # octile distance on the open grid
            want = max(x, y) + (SQRT2 - 1) * min(x, y)
            assert dist[x, y] == pytest.approx(want)
    walled = _plan(
        """
.....
.###.
...#.
.#.#.
.....
"""
    )
    h = walled.shape[1]
    d = shortest_path(walled.move_graph, method="D", indices=[2 * h + 1])[0].reshape(walled.shape)
    # from (2, 1), the pocket under the wall: out by (2, 0), around to (4, 2)
    assert d[2, 0] == pytest.approx(1.0)
    assert d[3, 0] == pytest.approx(SQRT2)
    assert d[4, 1] == pytest.approx(2 * SQRT2)  # (2,1)->(3,0)->(4,1): (3,1) is a wall
    assert d[4, 2] == pytest.approx(2 * SQRT2 + 1)
    assert d[0, 4] == pytest.approx(2 * SQRT2 + 1)  # (1, 2), (0, 3): (2, 2) and (0, 2) free
    assert np.isinf(d[1, 3])  # a wall
    g = walled.move_graph
    assert g.shape == (25, 25) and (g != g.T).nnz == 0  # undirected: every move reversible
    assert set(np.unique(g.data).round(6)) == {1.0, round(SQRT2, 6)}


def test_components_and_reachable_from() -> None:
    plan = _plan(
        """
..#...
..#...
###...
.#....
"""
    )
    right = plan.component_of((5, 0))
    assert right.sum() == 13 and not right[0, 0] and not right[0, 3]
    assert plan.component_of((0, 3)).sum() == 4 and plan.component_of((0, 0)).sum() == 1
    sub = plan.reachable_from((4, 2))
    assert sub.n_free == 13 and sub.resolution == plan.resolution and sub.name == plan.name
    assert (sub.free <= plan.free).all()
    assert sub.reachable_from((4, 2)) is sub  # already one region: the same plan
    with pytest.raises(MapError, match="not a free cell"):
        plan.component_of((2, 1))
    with pytest.raises(MapError, match="not a free cell"):
        plan.reachable_from((9, 9))


def test_diagonal_gap_between_walls_splits_regions() -> None:
    plan = _plan(
        """
...###
...###
###...
###...
"""
    )  # (2, 2) and (3, 1) meet at a corner; beside it (3, 2) and (2, 1) are walls
    assert not plan.can_move((2, 2), (1, -1))
    left, right = plan.component_of((0, 3)), plan.component_of((5, 0))
    assert left.sum() == right.sum() == 6 and not (left & right).any()
    free = plan.free.copy()
    free[2, 1] = True  # one side open: the diagonal is allowed, one region
    assert FloorPlan(free).component_of((0, 3)).sum() == 13


def test_nearest_free_orders_chebyshev_euclid_x_major() -> None:
    free = np.zeros((7, 7), dtype=bool)
    free[3, 3] = False
    free[5, 4] = free[4, 5] = True  # Chebyshev 2 from (3, 3), Euclid sqrt 5
    free[5, 5] = True  # Chebyshev 2, Euclid sqrt 8
    free[0, 6] = True  # Chebyshev 3
    plan = FloorPlan(free)
    assert plan.nearest_free((3, 3)) == (4, 5)  # the tie with (5, 4) goes x-major
    free[5, 3] = True  # Chebyshev 2, Euclid 2: nearer
    assert FloorPlan(free).nearest_free((3, 3)) == (5, 3)
    assert plan.nearest_free((4, 5)) == (4, 5)
    assert plan.nearest_free((-4, 10)) == (0, 6)  # from off the map too
    with pytest.raises(MapError, match="no free cell"):
        FloorPlan(np.zeros((3, 3), dtype=bool)).nearest_free((1, 1))


def test_digest_and_equality() -> None:
    free = np.ones((5, 4), dtype=bool)
    free[1, 2] = False
    a = FloorPlan(free, 0.25, (1.0, 2.0, 0.0), "a")
    b = FloorPlan(free.copy(), 0.25, (1.0, 2.0, 0.0), "b")
    assert a.digest == b.digest and a == b and hash(a) == hash(b)  # the name is not identity
    assert FloorPlan(free, 0.5).digest != a.digest  # resolution is
    moved = FloorPlan(free, 0.25, (0.0, 0.0, 0.0))
    assert moved.digest == a.digest and moved != a  # the origin is part of ==, not the digest
    other = free.copy()
    other[0, 0] = False
    assert FloorPlan(other, 0.25, (1.0, 2.0, 0.0)).digest != a.digest
    assert FloorPlan(free.T.copy(), 0.25).digest != FloorPlan(free, 0.25).digest  # shape
    assert a != "a" and FloorPlan.open(5, 4).digest == open_plan((5, 4)).digest


def test_metric_frame_and_validation() -> None:
    plan = FloorPlan(np.ones((4, 3), dtype=bool), 0.5, (10.0, -2.0, math.pi / 2))
    x, y = plan.to_metres((1, 0))  # (0.75, 0.25) in the map frame, rotated by 90 degrees
    assert (x, y) == pytest.approx((10.0 - 0.25, -2.0 + 0.75))
    assert FloorPlan.open(3, 3).to_metres((2, 1)) == (2.5, 1.5)
    assert plan.free_cells()[:4].tolist() == [[0, 0], [0, 1], [0, 2], [1, 0]]  # x-major
    assert not plan.free.flags.writeable
    for bad in (
        lambda: FloorPlan(np.ones((0, 3), dtype=bool)),
        lambda: FloorPlan(np.ones(3, dtype=bool)),
        lambda: FloorPlan(np.ones((2, 2), dtype=bool), 0.0),
        lambda: FloorPlan(np.ones((2, 2), dtype=bool), float("nan")),
        lambda: FloorPlan(np.ones((2, 2), dtype=bool), 1.0, (0.0, 0.0)),  # type: ignore[arg-type]
        lambda: FloorPlan(np.ones((2, 2), dtype=bool), 1.0, (0.0, float("inf"), 0.0)),
    ):
        with pytest.raises(MapError):
            bad()
