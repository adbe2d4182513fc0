"""world.visibility: the supercover line of sight against dense ray sampling on random maps.

The reference samples the segment between the two cell centres at many parameters t that
avoid the lattice corners, takes the cell each sample lies in, and requires every one free
(on the map). Where the segment passes *exactly* through a lattice corner (found with exact
rational arithmetic) it touches neither cell beside the corner; it is blocked there only
when both are walls (the squeeze rule of `world.floorplan`'s motion).
"""

from __future__ import annotations

from fractions import Fraction
from functools import cache
from itertools import pairwise

import numpy as np
import pytest

from vlmsearch.errors import MapError
from vlmsearch.world.actions import MOVES
from vlmsearch.world.floorplan import FloorPlan, open_plan
from vlmsearch.world.sensor import footprint_cells, footprint_offsets
from vlmsearch.world.visibility import line_of_sight, segment_cells, visibility

#: samples along each segment; the offset keeps every sample off the exact corners
N_SAMPLES = 4001
T = (np.arange(N_SAMPLES) + 0.5) / N_SAMPLES + 1e-7 * np.sqrt(2.0)
T = T[T < 1.0]


@cache
def _sampled_cells(dx: int, dy: int) -> frozenset[tuple[int, int]]:
    """Cells (relative to the start cell) of the sample points on the segment from the
    centre of (0, 0) to the centre of (dx, dy), both ends included."""
    x = np.floor(0.5 + T * dx).astype(int)
    y = np.floor(0.5 + T * dy).astype(int)
    return frozenset({(0, 0), (dx, dy), *zip(x.tolist(), y.tolist(), strict=True)})


@cache
def _corners(dx: int, dy: int) -> tuple[tuple[tuple[int, int], tuple[int, int]], ...]:
    """The two cells beside each lattice corner the segment passes exactly through, exactly:
    t in (0, 1) with ½ + t·dx and ½ + t·dy both integers."""
    if dx == 0 or dy == 0:
        return ()
    out = []
    for k in range(1, 2 * abs(dx)):  # ½ + t·dx integer  <=>  t = (2j − 1) / (2|dx|)
        t = Fraction(k, 2 * abs(dx))
        if k % 2 == 0:
            continue
        X, Y = Fraction(1, 2) + t * dx, Fraction(1, 2) + t * dy
        if Y.denominator != 1:
            continue
        X, Y = int(X), int(Y)
        sx, sy = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
        before = (X - 1 if sx > 0 else X, Y - 1 if sy > 0 else Y)
        after = (X if sx > 0 else X - 1, Y if sy > 0 else Y - 1)
        out.append(((after[0], before[1]), (before[0], after[1])))
    return tuple(out)


def _min_gap(dx: int, dy: int) -> float:
    """Smallest t-distance between two different lattice-line crossings of the segment: the
    shortest piece of a cell a sample must not miss (>= 1 / (2·|dx|·|dy|))."""
    ts = sorted(
        {Fraction(2 * k - 1, 2 * abs(d)) for d in (dx, dy) if d for k in range(1, abs(d) + 1)}
    )
    return float(min((b - a for a, b in pairwise(ts)), default=1))


def reference_sees(free: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Line of sight by dense ray sampling (see the module docstring)."""
    w, h = free.shape

    def ok(c: tuple[int, int]) -> bool:
        return 0 <= c[0] < w and 0 <= c[1] < h and bool(free[c[0], c[1]])

    dx, dy = b[0] - a[0], b[1] - a[1]
    if not all(ok((a[0] + cx, a[1] + cy)) for cx, cy in _sampled_cells(dx, dy)):
        return False
    return all(
        ok((a[0] + p[0], a[1] + p[1])) or ok((a[0] + q[0], a[1] + q[1]))
        for p, q in _corners(dx, dy)
    )


def _random_plan(rng: np.random.Generator, w: int, h: int, walls: float) -> FloorPlan:
    free = rng.random((w, h)) >= walls
    free[rng.integers(w), rng.integers(h)] = True  # never a map without a free cell
    return FloorPlan(free, name="random")


@pytest.mark.parametrize("radius", [1, 2, 3, 5])
def test_sampling_is_dense_enough(radius: int) -> None:
    for dx, dy in footprint_offsets(radius).tolist():
        if dx and dy:
            assert _min_gap(dx, dy) * N_SAMPLES >= 20, (dx, dy)


@pytest.mark.parametrize("radius", [1, 2, 3, 4, 6])
def test_segment_cells_is_the_sampled_supercover(radius: int) -> None:
    for dx, dy in footprint_offsets(radius).tolist():
        cells, corners = segment_cells(dx, dy)
        want = _sampled_cells(dx, dy) - {(0, 0), (dx, dy)}
        assert set(cells) == want, (dx, dy)
        assert len(cells) == len(set(cells))
        assert {frozenset(c) for c in corners} == {frozenset(c) for c in _corners(dx, dy)}
        assert not {c for pair in corners for c in pair} & set(cells)  # beside, not crossed


@pytest.mark.parametrize(
    ("seed", "shape", "walls", "radius"),
    [
        (0, (9, 7), 0.25, 1),
        (1, (10, 10), 0.3, 2),
        (2, (12, 9), 0.2, 3),
        (3, (8, 13), 0.35, 4),
        (4, (11, 11), 0.15, 5),
        (5, (6, 6), 0.5, 3),
    ],
)
def test_visibility_equals_dense_ray_sampling_on_random_maps(
    seed: int, shape: tuple[int, int], walls: float, radius: int
) -> None:
    rng = np.random.default_rng(seed)
    plan = _random_plan(rng, *shape, walls)
    vis = visibility(plan, radius)
    w, h = plan.shape
    n_seen = n_blocked = 0
    for ax in range(w):
        for ay in range(h):
            for dx, dy in footprint_offsets(radius).tolist():
                b = (ax + dx, ay + dy)
                want = reference_sees(plan.free, (ax, ay), b)
                assert vis.sees((ax, ay), b) == want, ((ax, ay), b)
                assert line_of_sight(plan.free, (ax, ay), b) == want, ((ax, ay), b)
                if plan.is_free((ax, ay)) and plan.is_free(b):
                    n_seen += want
                    n_blocked += not want
    assert n_seen > 50 and n_blocked >= 5  # the maps exercise both outcomes


def test_the_corner_squeeze_rule() -> None:
    # free (0, 0) and (1, 1); beside the shared corner (1, 0) and (0, 1)
    both = FloorPlan(np.array([[True, False], [False, True]]))
    one = FloorPlan(np.array([[True, True], [False, True]]))
    assert not visibility(both, 1).sees((0, 0), (1, 1))
    assert not line_of_sight(both.free, (1, 1), (0, 0))
    assert visibility(one, 1).sees((0, 0), (1, 1)) and visibility(one, 1).sees((1, 1), (0, 0))
    # a longer diagonal through two corners: one blocked pair is enough to block it
    free = np.ones((3, 3), dtype=bool)
    free[2, 1] = free[1, 2] = False  # the second corner (2, 2) has walls on both sides
    assert not line_of_sight(free, (0, 0), (2, 2))
    free[1, 2] = True
    assert line_of_sight(free, (0, 0), (2, 2))


@pytest.mark.parametrize(("shape", "radius"), [((7, 5), 1), ((9, 9), 2), ((4, 12), 3)])
def test_open_grid_view_is_the_footprint(shape: tuple[int, int], radius: int) -> None:
    vis = visibility(open_plan(shape), radius)
    for x in range(shape[0]):
        for y in range(shape[1]):
            np.testing.assert_array_equal(vis.cells((x, y)), footprint_cells((x, y), shape, radius))


@pytest.mark.parametrize("seed", range(4))
def test_wall_rows_empty_symmetry_and_moves_are_seen(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    plan = _random_plan(rng, 10, 8, 0.3)
    radius = 1 + seed
    vis = visibility(plan, radius)
    assert not vis.mask[~plan.free].any()
    w, h = plan.shape
    for a in np.argwhere(plan.free).tolist():
        for dx, dy in footprint_offsets(radius).tolist():
            b = (a[0] + dx, a[1] + dy)
            assert vis.sees(a, b) == (plan.on_map(b) and vis.sees(b, a)), (a, b)
        cells = vis.cells(a)
        assert all(plan.is_free(c) for c in cells.tolist())
        for move in plan.feasible_moves(a):  # a robot sees every cell it can step to
            assert vis.sees(a, (a[0] + move[0], a[1] + move[1]))
    for a in [(0, 0), (w - 1, h - 1)]:
        assert not vis.sees(a, (a[0] + radius + 1, a[1]))  # beyond the radius


def test_images_is_sight_within_the_camera_radius() -> None:
    plan = FloorPlan.open(9, 9)
    free = np.ones((9, 9), dtype=bool)
    free[5, 4] = False
    walled = FloorPlan(free)
    vis = visibility(walled, 3)
    assert vis.images((4, 4), (4, 6), 2) and not vis.images((4, 4), (4, 7), 2)
    assert vis.sees((4, 4), (4, 7))
    assert not vis.images((4, 4), (6, 4), 3)  # behind the wall at (5, 4)
    assert visibility(plan, 3).images((4, 4), (6, 4), 3)


def test_table_is_cached_per_map_and_radius() -> None:
    free = np.ones((6, 5), dtype=bool)
    free[2, 2] = False
    a, b = FloorPlan(free), FloorPlan(free.copy(), name="same cells")
    assert visibility(a, 2) is visibility(b, 2)  # the same digest
    assert visibility(a, 2) is not visibility(a, 1)
    with pytest.raises(MapError):
        visibility(a, -1)


def test_moves_and_sight_agree_on_the_diagonal() -> None:
    """Sight through a diagonal gap exactly where a diagonal move is allowed."""
    rng = np.random.default_rng(7)
    plan = _random_plan(rng, 12, 12, 0.45)
    vis = visibility(plan, 1)
    for x, y in np.argwhere(plan.free).tolist():
        for m, (dx, dy) in enumerate(MOVES):
            if dx and dy:
                assert plan.move_table[x, y, m] == vis.sees((x, y), (x + dx, y + dy))


def _bresenham_sees(free: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """The rule *not* chosen: the cells of Bresenham's line, one per step of the major axis."""
    w, h = free.shape
    (x0, y0), (x1, y1) = a, b
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x1 > x0 else -1), (1 if y1 > y0 else -1)
    err = dx + dy
    while True:
        if not (0 <= x0 < w and 0 <= y0 < h and free[x0, y0]):
            return False
        if (x0, y0) == (x1, y1):
            return True
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy


def test_the_reference_tells_bresenham_and_a_corner_blind_rule_apart() -> None:
    """The comparison above can fail: on the same random maps, Bresenham's line and the
    supercover without the corner rule both disagree with ray sampling somewhere."""
    rng = np.random.default_rng(3)
    plan = _random_plan(rng, 12, 12, 0.3)
    pairs = [
        ((x, y), (x + dx, y + dy))
        for x, y in np.argwhere(plan.free).tolist()
        for dx, dy in footprint_offsets(4).tolist()
        if plan.is_free((x + dx, y + dy))
    ]
    ref = {p: reference_sees(plan.free, *p) for p in pairs}
    assert any(_bresenham_sees(plan.free, a, b) != ref[(a, b)] for a, b in pairs)

    def corner_blind(a: tuple[int, int], b: tuple[int, int]) -> bool:
        cells, _ = segment_cells(b[0] - a[0], b[1] - a[1])
        return all(plan.is_free((a[0] + cx, a[1] + cy)) for cx, cy in cells)

    assert any(corner_blind(a, b) != ref[(a, b)] for a, b in pairs)
