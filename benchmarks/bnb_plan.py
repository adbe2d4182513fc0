"""Branch-and-bound planning (`eig:search=bnb`, issue 28): time and peak memory per plan.

One plan = a full `eig` step (tables, search, the chosen path's I_sp / I_sem) on mid-episode
beliefs of real α = β = 0.5 episodes (paper preset, 30 moves): the paper's 20×20 (seeds 3
and 1) and a 60×60 with N = 30 (seed 1). H = 5, 7, 8, 10 by branch and bound; enumeration at
H = 5 (and H = 7 with --enum7: ~2 GB) for comparison, with the check that both pick the same
path. Memory: tracemalloc's peak during one warm plan (NumPy reports its buffers to it;
enumeration's cached prefix tree is built before and not counted), and the peak RSS of a
fresh process around its first, cold plan (tree built, as a run's first step), given as
the rise over the process's peak before the plan (imports, the episode that made the
belief).

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bnb_plan.py [--n 5] [--enum7]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_planner import mid_episode_view
from vlmsearch.config import Preset, get_preset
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


def cold_rss(world: str, search: str, h: int) -> str:
    """ "BEFORE → AFTER MB": a fresh process's peak RSS before and after its first plan."""
    out = subprocess.run(
        [sys.executable, __file__, "--cold", world, search, str(h)],
        capture_output=True,
        text=True,
        check=True,
    )
    before, after = (float(x) for x in out.stdout.split()[-2:])
    return f"{before:.0f} → {after:.0f} MB"


def _cold(world: str, search: str, h: int) -> None:
    preset, seed = WORLDS[world]
    view = AgentView(**{**mid_episode_view(preset(), seed, 30).__dict__, "horizon": h})
    before = _peak_rss_kib()
    EIGPlanner(0.5, 0.5, search=search).plan(view, np.random.default_rng(0))
    print(before / 1024, _peak_rss_kib() / 1024)


def _peak_rss_kib() -> float:
    """This process's peak RSS: VmHWM (Linux; ru_maxrss survives fork + exec, so a child of
    a large parent would report the parent's), else ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def _big() -> Preset:
    return get_preset("paper").with_overrides(world={"width": 60, "height": 60, "n_candidates": 30})


WORLDS = {
    "20x20 seed 3": (lambda: get_preset("paper"), 3),
    "20x20 seed 1": (lambda: get_preset("paper"), 1),
    "60x60 N=30": (_big, 1),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=5, help="timed plans per row (median)")
    ap.add_argument("--enum7", action="store_true", help="also enumerate H = 7 (~2 GB)")
    ap.add_argument("--cold", nargs=3, metavar=("WORLD", "SEARCH", "H"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.cold:
        _cold(args.cold[0], args.cold[1], int(args.cold[2]))
        return
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    print(
        "\n| belief | search | H | median | peak warm (tracemalloc) | peak RSS, cold plan "
        "| nodes | same path |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, (preset, seed) in WORLDS.items():
        base = mid_episode_view(preset(), seed, 30)
        enum_path: dict[int, tuple] = {}
        enum_h = (5, 7) if args.enum7 else (5,)
        for h in enum_h:
            view = AgentView(**{**base.__dict__, "horizon": h})
            ms, mb, info = measure(view, EIGPlanner(0.5, 0.5), max(1, args.n if h < 7 else 1))
            enum_path[h] = info["path"]
            rss = cold_rss(label, "enumerate", h) if h == 7 else "—"
            print(f"| {label} | enumerate | {h} | {ms:.1f} ms | {mb:.0f} MB | {rss} | {8**h} | — |")
        for h in (5, 7, 8, 10):
            view = AgentView(**{**base.__dict__, "horizon": h})
            ms, mb, info = measure(view, EIGPlanner(0.5, 0.5, search="bnb"), args.n)
            same = "yes" if enum_path.get(h) == info["path"] else "—"
            if h in enum_path and enum_path[h] != info["path"]:
                same = "NO"
            rss = cold_rss(label, "bnb", h) if h in (7, 10) else "—"
            print(
                f"| {label} | bnb | {h} | {ms:.1f} ms | {mb:.0f} MB | {rss} | "
                f"{int(info['bnb_nodes'])} | {same} |"
            )


if __name__ == "__main__":
    main()
