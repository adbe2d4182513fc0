"""Planner speed: one full `eig` plan on a mid-episode belief, and whole-episode throughput.

Issue 6 target: <= 10 ms median for one plan at H = 5 on a 20x20 grid with both EIG terms,
one core. Also reported: H = 1..6, grid sizes 20/50/100, the cost of a plan right after
a new VLM answer (semantic cache miss), and the per-step cost of whole episodes (planning
vs everything else), extrapolated to the paper study (7 conditions x 40 trials).

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_planner.py [--n 300] [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import time
from typing import Any

import numpy as np

from vlmsearch.agent import Agent
from vlmsearch.config import Preset, VLMConfig, get_preset
from vlmsearch.env import SearchEnv
from vlmsearch.episode import _default_model, default_backend, run_episode
from vlmsearch.planning import AgentView, make_planner
from vlmsearch.planning.tree import path_tree
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import Declare


def mid_episode_view(preset: Preset, seed: int, steps: int) -> AgentView:
    """Run a real (α = β = 0.5) episode for `steps` moves and return the agent's view."""
    env = SearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    task = env.task
    agent = Agent(
        task,
        make_planner("eig", alpha=0.5, beta=0.5),
        sensor=preset.sensor,
        search=preset.search,
        observation_model=_default_model(task.vocabulary.name),
        perception=Perception(
            default_backend(VLMConfig()),
            get_interface("direct-score"),
            attribute_queries(task.vocabulary),
        ),
        rng=env.world.planner_rng(),
    )
    for _ in range(steps):
        action = agent.act(obs)
        if isinstance(action, Declare):  # identified early: plan from where it stopped
            break
        obs, *_ = env.step(action)
    return agent.view()


def time_plans(view: AgentView, planner: Any, n: int, *, cold_semantic: bool = False) -> np.ndarray:
    rng = np.random.default_rng(0)
    planner.plan(view, rng)  # warm caches (path tree, semantic model, spatial table)
    out = np.empty(n)
    for i in range(n):
        if cold_semantic and planner._gain is not None and planner._gain._stacked is not None:
            # one candidate just got a new answer: its hypothetical odds are resampled
            planner._gain._cache.pop(planner._gain._stacked[0][-1], None)
            planner._gain._stacked = None
            # and the tables of the last state are not reused (`gains_by_answers`' memo)
            planner._gain._last_gains = None
            planner._gain._last_thin = None
        t0 = time.perf_counter()
        planner.plan(view, rng)
        out[i] = time.perf_counter() - t0
    return out * 1e3


def row(label: str, ms: np.ndarray) -> str:
    return f"| {label} | {np.median(ms):.2f} ms | {np.percentile(ms, 90):.2f} ms |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and episodes")
    args = ap.parse_args()
    n = 40 if args.quick else args.n
    paper = get_preset("paper")
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )

    t0 = time.perf_counter()
    path_tree(5, 1, False)
    print(f"cold path tree H=5: {(time.perf_counter() - t0) * 1e3:.0f} ms (once per process)")

    view = mid_episode_view(paper, 3, 30)
    print(f"mid-episode view: step {view.step}, {view.semantic.n_discovered} candidates known")
    print("\n| plan (20x20, mid-episode) | median | p90 |\n|---|---|---|")
    for label, params in (
        ("eig α=β=0.5, H=5", {"alpha": 0.5, "beta": 0.5}),
        ("eig α=1, β=0, H=5", {"alpha": 1.0, "beta": 0.0}),
        ("eig α=0, β=1, H=5", {"alpha": 0.0, "beta": 1.0}),
    ):
        print(row(label, time_plans(view, make_planner("eig", **params), n)))
    print(
        row(
            "eig α=β=0.5, H=5, right after a new VLM answer",
            time_plans(view, make_planner("eig", alpha=0.5, beta=0.5), n, cold_semantic=True),
        )
    )
    print(
        row(
            "eig α=β=0.5, H=5, spatial='mc' (64 maps)",
            time_plans(
                view, make_planner("eig", alpha=0.5, beta=0.5, spatial="mc"), max(n // 4, 10)
            ),
        )
    )

    print("\n| horizon (20x20, α=β=0.5) | median | p90 |\n|---|---|---|")
    for h in range(1, 7):
        path_tree(h, 1, False)
        reps = n if h < 6 else max(n // 10, 10)
        ms = time_plans(view, make_planner("eig", alpha=0.5, beta=0.5, horizon=h), reps)
        print(row(f"H={h} ({8**h} paths)", ms))

    print("\n| grid (H=5, α=β=0.5, mid-episode) | median | p90 |\n|---|---|---|")
    for side, n_cand in ((20, 10), (50, 60), (100, 250)):
        preset = paper.with_overrides(world={"width": side, "height": side, "n_candidates": n_cand})
        v = mid_episode_view(preset, 1, 30)
        print(row(f"{side}x{side}, N={n_cand}", time_plans(v, make_planner("eig"), n)))

    print(
        "\n| whole episodes (paper preset) | episodes | steps/episode | ms/step all | "
        "ms/step planning |\n|---|---|---|---|---|"
    )
    seeds = range(4 if args.quick else 12)
    # the profile's own VLM, as these timings always ran (not the preset's fitted one), so
    # their states and numbers stay comparable with earlier runs
    vlm = default_backend(VLMConfig())
    total = 0.0
    for label, planner, params in (
        ("random", "random", {}),
        ("coverage", "coverage", {}),
        ("eig(1,0)", "eig", {"alpha": 1.0, "beta": 0.0}),
        ("eig(.5,.5)", "eig", {"alpha": 0.5, "beta": 0.5}),
        ("eig(0,1)", "eig", {"alpha": 0.0, "beta": 1.0}),
    ):
        t0 = time.perf_counter()
        res = [run_episode(paper, planner, params, s, backend=vlm) for s in seeds]
        wall = time.perf_counter() - t0
        steps = sum(r.steps for r in res)
        plan = sum(r.plan_ms_total for r in res)
        per_ep = wall / len(res)
        total += per_ep * (40 * (3 if planner == "eig" and params["alpha"] == 0.5 else 1))
        print(
            f"| {label} | {len(res)} | {steps / len(res):.0f} | {wall * 1e3 / steps:.2f} | "
            f"{plan / steps:.2f} |"
        )
    print(
        f"\nextrapolated paper study (7 conditions x 40 trials; the three middle EIG "
        f"weightings timed as (.5,.5)): {total:.0f} s on one core, {total / 2:.0f} s on two"
    )


if __name__ == "__main__":
    main()
