"""Path enumeration (eq. 1–2) against a brute-force recursion, and the cached prefix tree."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vlmsearch.errors import ConfigError
from vlmsearch.planning import MOVE_OFFSETS, enumerate_paths, feasible_moves
from vlmsearch.planning.paths import move_sequences
from vlmsearch.planning.tree import path_tree


def brute_force(start: tuple[int, int], horizon: int, shape: tuple[int, int]) -> set[tuple]:
    out: set[tuple] = set()

    def rec(pos: tuple[int, int], path: tuple) -> None:
        if len(path) == horizon:
            out.add(path)
            return
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if (dx, dy) == (0, 0):
                    continue
                nxt = (pos[0] + dx, pos[1] + dy)
                if 0 <= nxt[0] < shape[0] and 0 <= nxt[1] < shape[1]:
                    rec(nxt, (*path, nxt))

    rec(start, ())
    return out


def as_set(paths: np.ndarray) -> set[tuple]:
    return {tuple(map(tuple, p.tolist())) for p in paths}


def test_interior_count_is_8_to_the_h() -> None:
    for h in range(1, 6):
        paths = enumerate_paths((10, 10), h, (20, 20))
        assert paths.shape == (8**h, h, 2)
    assert len(enumerate_paths((10, 10), 5, (20, 20))) == 32768


def test_border_and_corner_have_fewer() -> None:
    interior = len(enumerate_paths((10, 10), 5, (20, 20)))
    edge = len(enumerate_paths((0, 10), 5, (20, 20)))
    corner = len(enumerate_paths((0, 0), 5, (20, 20)))
    assert corner < edge < interior


@pytest.mark.parametrize(
    ("start", "horizon", "shape"),
    [
        ((0, 0), 3, (1, 5)),
        ((0, 2), 4, (1, 5)),
        ((3, 0), 4, (6, 1)),
        ((0, 0), 4, (2, 2)),
        ((1, 1), 3, (2, 2)),
        ((1, 2), 4, (3, 4)),
        ((0, 0), 5, (3, 3)),
        ((2, 2), 3, (5, 5)),
        ((0, 0), 2, (1, 1)),
    ],
)
def test_matches_brute_force(start: tuple[int, int], horizon: int, shape: tuple[int, int]) -> None:
    paths = enumerate_paths(start, horizon, shape)
    expected = brute_force(start, horizon, shape)
    assert len(paths) == len(expected)
    assert as_set(paths) == expected


@given(
    w=st.integers(1, 6),
    h=st.integers(1, 6),
    horizon=st.integers(1, 4),
    data=st.data(),
)
def test_property_feasible_connected_complete(w: int, h: int, horizon: int, data) -> None:  # type: ignore[no-untyped-def]
    start = (data.draw(st.integers(0, w - 1)), data.draw(st.integers(0, h - 1)))
    paths = enumerate_paths(start, horizon, (w, h))
    assert as_set(paths) == brute_force(start, horizon, (w, h))
    if len(paths):
        full = np.concatenate([np.broadcast_to(np.array(start), (len(paths), 1, 2)), paths], 1)
        steps = np.diff(full, axis=1)
        assert np.abs(steps).max() == 1 and (np.abs(steps).max(axis=2) == 1).all()
        assert paths[..., 0].min() >= 0 and paths[..., 0].max() < w
        assert paths[..., 1].min() >= 0 and paths[..., 1].max() < h


def test_order_is_base8_first_move_most_significant() -> None:
    offsets, _ = move_sequences(3)
    idx = 3 * 64 + 5 * 8 + 7
    np.testing.assert_array_equal(offsets[idx, 0], MOVE_OFFSETS[3])
    np.testing.assert_array_equal(offsets[idx, 1] - offsets[idx, 0], MOVE_OFFSETS[5])
    np.testing.assert_array_equal(offsets[idx, 2] - offsets[idx, 1], MOVE_OFFSETS[7])


def test_feasible_moves() -> None:
    assert len(feasible_moves((5, 5), (10, 10))) == 8
    assert len(feasible_moves((0, 0), (10, 10))) == 3
    assert len(feasible_moves((0, 0), (1, 1))) == 0
    assert {tuple(m) for m in feasible_moves((0, 2), (1, 5))} == {(0, -1), (0, 1)}


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError):
        enumerate_paths((0, 0), 0, (5, 5))
    with pytest.raises(ConfigError):
        enumerate_paths((5, 0), 2, (5, 5))
    with pytest.raises(ConfigError):
        enumerate_paths((0, 0), 9, (5, 5))


RADII = [(1, None), (1, 0), (2, 0), (2, 1), (2, 2)]  # (detection R, imaging R_img)


@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "ri"), RADII)
def test_tree_counts_match_direct_counting(requery: bool, r: int, ri: int | None) -> None:
    """Prefix-tree codes: looks (radius R), opportunities (radius R_img) equal direct counts."""
    h = 4
    tree = path_tree(h, r, requery, ri)
    ri = r if ri is None else ri
    assert tree.image_radius == ri
    side, c0 = tree.side, tree.centre
    rng = np.random.default_rng(0)
    fov = np.array([(i, j) for i in range(-r, r + 1) for j in range(-r, r + 1)])
    for t, level in enumerate(tree.levels, start=1):
        prefixes = move_sequences(t)[0].astype(int)
        for node in rng.choice(len(prefixes), size=min(40, len(prefixes)), replace=False):
            pos = prefixes[node]
            earlier = [tuple(p) for p in pos[:-1]]
            here = tuple(pos[-1])
            new = here not in earlier
            assert bool(level.new[node]) == (True if requery else new)
            distinct = list(dict.fromkeys(earlier))
            for f, off in enumerate(fov):
                cell = np.array(here) + off
                n_prev = sum(np.abs(np.array(e) - cell).max() <= r for e in earlier)
                imaged = [np.abs(np.array(e) - cell).max() <= ri for e in earlier]
                near = [np.abs(np.array(e) - cell).max() <= ri for e in distinct]
                m_prev = sum(imaged) if requery else sum(near)
                chance = (requery or new) and np.abs(off).max() <= ri
                code = int(level.code[f, node])
                win = code % (side * side)
                rest = code // (side * side)
                assert win == (cell[0] + c0) * side + (cell[1] + c0)
                assert rest % 2 == int(chance)
                assert (rest // 2) % h == m_prev
                assert rest // 2 // h == n_prev


@pytest.mark.parametrize("requery", [False, True])
def test_tree_with_the_full_imaging_range_is_the_radius_only_tree(requery: bool) -> None:
    """R_img = R and R_img = None share one cached tree; R_img > R is refused."""
    for r in (0, 1, 2):
        assert path_tree(4, r, requery) is path_tree(4, r, requery, r)
    with pytest.raises(ConfigError):
        path_tree(3, 1, requery, 2)
    with pytest.raises(ConfigError):
        path_tree(3, 1, requery, -1)
