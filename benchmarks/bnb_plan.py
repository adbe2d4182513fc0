"""Branch-and-bound planning (`eig:search=bnb`, issue 28): time and peak memory per plan.

One plan = a full `eig` step (tables, search, the chosen path's I_sp / I_sem) on mid-episode
beliefs of real α = β = 0.5 episodes (paper preset, 30 moves): the paper's 20×20 (seeds 3
and 1) and a 60×60 with N = 30 (seed 1). H = 5, 7, 8, 10 by branch and bound; enumeration at
H = 5 (and H = 7 with --enum7: ~2 GB) for comparison, with the check that both pick the same
path. Peak memory is tracemalloc's peak during one plan (NumPy reports its buffers to it),
caches warm (the semantic model and, for enumeration, the prefix tree built before).

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bnb_plan.py [--n 5] [--enum7]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_planner import mid_episode_view
from vlmsearch.config import get_preset
from vlmsearch.planning import AgentView, EIGPlanner


def measure(view: AgentView, planner: EIGPlanner, n: int) -> tuple[float, float, dict]:
    """(median ms, peak MB of one plan, the plan's info), caches warm."""
    rng = np.random.default_rng(0)
    res = planner.plan(view, rng)  # warm: semantic model, spatial table, prefix tree
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        planner.plan(view, rng)
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    planner.plan(view, rng)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return float(np.median(times) * 1e3), peak / 2**20, {**res.info, "path": res.path}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=5, help="timed plans per row (median)")
    ap.add_argument("--enum7", action="store_true", help="also enumerate H = 7 (~2 GB)")
    args = ap.parse_args()
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    paper = get_preset("paper")
    big = paper.with_overrides(world={"width": 60, "height": 60, "n_candidates": 30})
    worlds = [("20x20 seed 3", paper, 3), ("20x20 seed 1", paper, 1), ("60x60 N=30", big, 1)]
    print("\n| belief | search | H | median | peak (tracemalloc) | nodes | same path |")
    print("|---|---|---|---|---|---|---|")
    for label, preset, seed in worlds:
        base = mid_episode_view(preset, seed, 30)
        enum_path: dict[int, tuple] = {}
        enum_h = (5, 7) if args.enum7 else (5,)
        for h in enum_h:
            view = AgentView(**{**base.__dict__, "horizon": h})
            ms, mb, info = measure(view, EIGPlanner(0.5, 0.5), max(1, args.n if h < 7 else 1))
            enum_path[h] = info["path"]
            print(f"| {label} | enumerate | {h} | {ms:.1f} ms | {mb:.0f} MB | {8**h} | — |")
        for h in (5, 7, 8, 10):
            view = AgentView(**{**base.__dict__, "horizon": h})
            ms, mb, info = measure(view, EIGPlanner(0.5, 0.5, search="bnb"), args.n)
            same = "yes" if enum_path.get(h) == info["path"] else "—"
            if h in enum_path and enum_path[h] != info["path"]:
                same = "NO"
            print(
                f"| {label} | bnb | {h} | {ms:.1f} ms | {mb:.0f} MB | "
                f"{int(info['bnb_nodes'])} | {same} |"
            )


if __name__ == "__main__":
    main()
