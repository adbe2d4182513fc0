"""Plan time per step of every planner of the side-by-side study (docs/baselines.md).

One *plan* is one `planner.plan(view, rng)` on the same mid-episode belief as
`bench_planner.py` (paper preset, a real α = β = 0.5 episode, seed 3, stopped after 30
moves). For POUCT also the number of simulations a wall-clock budget buys, and the time a
fixed number of simulations takes (the reproducible setting).

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_baselines.py [--n 30] [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import time

import numpy as np

from bench_planner import mid_episode_view
from vlmsearch.config import get_preset
from vlmsearch.planning import make_planner
from vlmsearch.planning.pouct import pomdp_available
from vlmsearch.study.conditions import parse_condition

SPECS = [
    "random",
    "coverage",
    "frontier",
    "greedy",
    "eig:alpha=1:beta=0",
    "eig:alpha=0.5:beta=0.5",
    "eig:alpha=0:beta=1",
]
POUCT = [
    "pouct:budget_ms=10",
    "pouct:budget_ms=100",
    "pouct:budget_ms=1000",
    "pouct:num_sims=100",
    "pouct:num_sims=1000",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=30, help="plans per planner (POUCT-1 s: n/6)")
    ap.add_argument("--quick", action="store_true", help="5 plans each")
    args = ap.parse_args()
    n = 5 if args.quick else args.n
    view = mid_episode_view(get_preset("paper"), seed=3, steps=30)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"mid-episode view: {view.semantic.n_discovered} candidates known, step {view.step}")
    print("| planner | median ms | p90 ms | simulations per plan (median) |")
    print("|---|---|---|---|")
    specs = SPECS + (POUCT if pomdp_available() else [])
    for spec in specs:
        cond = parse_condition(spec)
        planner = make_planner(cond.planner, **cond.params_dict())
        reps = max(2, n // 6) if "1000" in spec else n
        rng = np.random.default_rng(0)
        planner.reset()
        planner.plan(view, rng)  # warm caches
        times, sims = [], []
        for _ in range(reps):  # no reset between plans: caches persist as within an episode
            t0 = time.perf_counter()
            res = planner.plan(view, rng)
            times.append((time.perf_counter() - t0) * 1e3)
            if "sims" in res.info:
                sims.append(res.info["sims"])
        t = np.asarray(times)
        s = f"{np.median(sims):.0f}" if sims else "—"
        print(f"| `{spec}` | {np.median(t):.2f} | {np.percentile(t, 90):.2f} | {s} |")
    if not pomdp_available():
        print("(pouct skipped: pip install 'vlmsearch[pomdp]')")


if __name__ == "__main__":
    main()
