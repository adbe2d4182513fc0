"""The EIG planner on a 100×100 floor plan with walls, against the open 100×100 grid.

Issue 27 targets: one `eig` plan at H = 5 on a 100×100 map with walls at most 2× the
open-grid plan of the same size; the visibility table of a 100×100 map in at most 1 s,
cached per map.

The map is generated here, deterministically (the built-in plans are smaller than
100×100): 5×4 rooms behind one-cell walls with two-cell doors, furniture blocks, and short
diagonal walls (whose corners hide cells even from a 3×3 footprint). The mid-episode view
comes from a real α = β = 0.5 episode (paper preset, N = 250, seed 1, 30 moves), as in
`bench_planner.py`'s grid table. A plan is timed three ways:

* warm — the same view again and again (the planning window's feasibility mask and
  line-of-sight codes come from the per-window cache);
* cold window — the window cache cleared before every plan (a robot in a window it has
  never planned from: what most steps of an episode pay);
* whole episodes — planning ms per step of real episodes on the map and on the open grid.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/map_plan.py [--n 200] [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import itertools

from bench_planner import mid_episode_view, row, time_plans
from vlmsearch.config import VLMConfig, get_preset
from vlmsearch.episode import default_backend, run_episode
from vlmsearch.planning import eig as eig_module
from vlmsearch.planning import make_planner
from vlmsearch.planning.tree import path_tree
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import load_map
from vlmsearch.world.visibility import _visibility, visibility

SIDE = 100


def rooms_map(seed: int = 0) -> np.ndarray:
    """(100, 100) free mask [x, y]: rooms, doors, furniture, a few diagonal walls."""
    rng = np.random.default_rng(seed)
    free = np.ones((SIDE, SIDE), dtype=bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    xs, ys = (20, 40, 60, 80), (25, 50, 75)
    for x in xs:
        free[x, :] = False
    for y in ys:
        free[:, y] = False
    edges_x = (0, *xs, SIDE - 1)
    edges_y = (0, *ys, SIDE - 1)
    for x in xs:  # a door in every wall segment between two rooms
        for lo, hi in itertools.pairwise(edges_y):
            d = int(rng.integers(lo + 2, hi - 3))
            free[x, d : d + 2] = True
    for y in ys:
        for lo, hi in itertools.pairwise(edges_x):
            d = int(rng.integers(lo + 2, hi - 3))
            free[d : d + 2, y] = True
    for _ in range(40):  # furniture: 2..4 × 2..3 blocks
        w, h = int(rng.integers(2, 5)), int(rng.integers(2, 4))
        x, y = int(rng.integers(3, SIDE - 3 - w)), int(rng.integers(3, SIDE - 3 - h))
        free[x : x + w, y : y + h] = False
    for _ in range(12):  # short diagonal walls
        x, y = int(rng.integers(5, SIDE - 10)), int(rng.integers(5, SIDE - 10))
        for k in range(5):
            free[x + k, y + k] = False
    return free


def write_text_map(free: np.ndarray, path: Path) -> None:
    """A text map (`#` wall, `.` free; the first line is the top row, y = H − 1)."""
    lines = [
        "".join("." if free[x, y] else "#" for x in range(free.shape[0]))
        for y in range(free.shape[1] - 1, -1, -1)
    ]
    path.write_text("\n".join(lines) + "\n")


def time_cold(view, planner, n: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    planner.plan(view, rng)
    out = np.empty(n)
    for i in range(n):
        eig_module._WINDOW_CACHE.clear()
        t0 = time.perf_counter()
        planner.plan(view, rng)
        out[i] = time.perf_counter() - t0
    return out * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and episodes")
    args = ap.parse_args()
    n = 30 if args.quick else args.n
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    free = rooms_map()
    tmp = Path(tempfile.mkdtemp())
    map_file = tmp / "rooms100.txt"
    write_text_map(free, map_file)
    plan = load_map(str(map_file))
    assert plan.shape == (SIDE, SIDE) and np.array_equal(plan.free, free)
    print(f"map: {SIDE}x{SIDE}, {plan.n_free} free cells ({plan.n_free / SIDE**2:.0%})")

    print("\n| visibility table (100x100) | first call | cached |\n|---|---|---|")
    for r in (1, 2, 3):
        firsts, hits = [], []
        for _ in range(3 if args.quick else 7):
            _visibility.cache_clear()
            fresh = FloorPlan(plan.free, plan.resolution, plan.origin, plan.name)
            t0 = time.perf_counter()
            visibility(fresh, r)
            firsts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            visibility(fresh, r)
            hits.append(time.perf_counter() - t0)
        print(f"| R = {r} | {np.median(firsts) * 1e3:.1f} ms | {np.median(hits) * 1e6:.1f} µs |")

    paper = get_preset("paper")
    for h in (5,):
        path_tree(h, 1, False)
        path_tree(h, 2, False)
    print("\n| plan (H=5, α=β=0.5, N=250, mid-episode) | median | p90 |\n|---|---|---|")
    for r in (1, 2):
        sensor = {"radius": r}
        open_preset = paper.with_overrides(
            world={"width": SIDE, "height": SIDE, "n_candidates": 250}, sensor=sensor
        )
        map_preset = paper.with_overrides(
            world={"map": str(map_file), "n_candidates": 250}, sensor=sensor
        )
        v_open = mid_episode_view(open_preset, 1, 30)
        v_map = mid_episode_view(map_preset, 1, 30)
        assert v_map.floor_plan is not None and not v_map.floor_plan.is_open
        win = eig_module.map_window(v_map.floor_plan, v_map.position, path_tree(5, r, False))
        kind = "line-of-sight codes" if win.codes is not None else "open-grid codes exact"
        print(row(f"R={r} open 100x100", time_plans(v_open, make_planner("eig"), n)))
        print(row(f"R={r} map, warm window ({kind})", time_plans(v_map, make_planner("eig"), n)))
        print(row(f"R={r} map, cold window ({kind})", time_cold(v_map, make_planner("eig"), n)))

    print(
        "\n| whole episodes (α=β=0.5, N=250) | episodes | steps/episode | ms/step planning |"
        "\n|---|---|---|---|"
    )
    vlm = default_backend(VLMConfig())
    seeds = range(2 if args.quick else 6)
    for r in (1, 2):
        for label, world in (
            ("open 100x100", {"width": SIDE, "height": SIDE, "n_candidates": 250}),
            ("map 100x100", {"map": str(map_file), "n_candidates": 250}),
        ):
            preset = paper.with_overrides(world=world, sensor={"radius": r})
            res = [run_episode(preset, "eig", {}, s, backend=vlm) for s in seeds]
            steps = sum(x.steps for x in res)
            plan_ms = sum(x.plan_ms_total for x in res)
            print(
                f"| R={r} {label} | {len(res)} | {steps / len(res):.0f} | {plan_ms / steps:.2f} |"
            )


if __name__ == "__main__":
    main()
