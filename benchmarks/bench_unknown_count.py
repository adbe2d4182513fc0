"""Plan time under an unknown candidate count vs the known count (issue 14: <= 2x at H = 5).

One *plan* is a full balanced `eig` step (H = 5, 20x20, paper preset) on a mid-episode
belief: a real episode (seed 3) run for 30 moves under each `search.candidate_count` mode.
Under `unknown` the agent also refreshes its count block (Poisson-binomial of the open
cells, count posterior, the after-discovery tables) after every occupancy update; that
refresh is timed separately and added, so "plan + count" is what one step costs the
agent beyond perception. Whole episodes report the agent's own median plan time.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_unknown_count.py [--n 300]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import time

import numpy as np

from vlmsearch.agent import Agent
from vlmsearch.config import VLMConfig, apply_overrides, get_preset
from vlmsearch.env import SearchEnv
from vlmsearch.episode import _default_model, default_backend, run_episode
from vlmsearch.planning import make_planner
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import Declare

MODES = ("known", "assumed:10", "unknown")


def mid_episode_agent(mode: str, seed: int, steps: int) -> Agent:
    preset = apply_overrides(get_preset("paper"), [f"search.candidate_count={mode}"])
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
        blur=preset.blur,
    )
    for _ in range(steps):
        action = agent.act(obs)
        if isinstance(action, Declare):
            break
        obs, *_ = env.step(action)
    return agent


def timed(fn: object, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        out[i] = time.perf_counter() - t0
    return out * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=3)
    args = ap.parse_args()
    print("| mode | plan median | plan p90 | count refresh median | plan + count |")
    print("|---|---|---|---|---|")
    base = None
    for mode in MODES:
        agent = mid_episode_agent(mode, 3, 30)
        view, planner = agent.view(), agent.planner
        rng = np.random.default_rng(0)
        planner.plan(view, rng)  # warm caches
        plan = timed(lambda v=view, p=planner, r=rng: p.plan(v, r), args.n)
        count = timed(agent._update_count, args.n)
        total = float(np.median(plan) + np.median(count))
        base = total if base is None else base
        print(
            f"| {mode} | {np.median(plan):.2f} ms | {np.percentile(plan, 90):.2f} ms | "
            f"{np.median(count):.3f} ms | {total:.2f} ms ({total / base:.2f}x known) |"
        )
    print()
    print("| mode | episodes | median of per-episode median plan time |")
    print("|---|---|---|")
    vlm = default_backend(VLMConfig())  # the profile's own VLM, as these timings always ran
    for mode in MODES:
        preset = apply_overrides(get_preset("paper"), [f"search.candidate_count={mode}"])
        med = [
            run_episode(preset, "eig", {"alpha": 0.5, "beta": 0.5}, s, backend=vlm).plan_ms_median
            for s in range(args.episodes)
        ]
        print(f"| {mode} | {args.episodes} | {np.median(med):.2f} ms |")


if __name__ == "__main__":
    main()
