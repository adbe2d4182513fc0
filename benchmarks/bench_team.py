"""Coordinated team plan (K = 3, H = 5) against a single-robot plan (issue 16).

Target: one sequential greedy plan of a 3-robot team within 4x one single-robot EIG plan.
States: a 3-robot full-sharing team on the paper preset is run for `--warm` team steps per
seed; at that state the team plan (`plan_team`, coordinated) and one robot's plan
(`EIGPlanner.plan`, robot 0's view of the same belief) are timed `--reps` times each,
interleaved: each rep times the team plan, then a single-robot planner on each robot's view
(every robot's view is a single-robot sample). Each planner is warmed once per state (its
caches are those of an episode). Times are the process's CPU time (`time.process_time`,
one thread): on a shared, loaded machine a wall clock stretches a 7 ms call over several
scheduler slices while a 1 ms call often fits one, which biases the ratio.

    .venv/bin/python benchmarks/bench_team.py [--seeds 5] [--warm 10] [--reps 30]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from vlmsearch.config import VLMConfig, apply_overrides, get_preset
from vlmsearch.env.team import TeamSearchEnv
from vlmsearch.episode import _default_model, default_backend
from vlmsearch.planning.coordinated import ClaimAwareEIG, plan_team
from vlmsearch.planning.eig import EIGPlanner
from vlmsearch.team.agent import TeamAgent
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception


def states(seeds: int, warm: int, k: int):  # type: ignore[no-untyped-def]
    p = apply_overrides(get_preset("paper"), [f"team.robots={k}"])
    for seed in range(seeds):
        env = TeamSearchEnv(p)
        obs, _ = env.reset(seed=seed)
        tasks = [env.task(i) for i in range(k)]
        iface = get_interface(p.search.interface)
        queries = attribute_queries(tasks[0].vocabulary)
        team = TeamAgent(
            tasks,
            [ClaimAwareEIG() for _ in tasks],
            team=p.team,
            sensor=p.sensor,
            search=p.search,
            observation_model=_default_model(tasks[0].vocabulary.name),
            perception=lambda: Perception(default_backend(VLMConfig()), iface, queries),  # noqa: B023
            rng=env.world.planner_rng(),
            blur=p.blur,
        )
        for _ in range(warm):
            obs = env.step(team.act(obs))[0]
        team.observe(obs)
        yield [
            dataclasses.replace(team.brain_of(i).view(), position=team.positions[i])
            for i in range(k)
        ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--warm", type=int, default=10)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--robots", type=int, default=3)
    a = ap.parse_args()
    team_ms: list[float] = []
    one_ms: list[float] = []
    ind_ms: list[float] = []
    for views in states(a.seeds, a.warm, a.robots):
        planners = [ClaimAwareEIG() for _ in views]
        singles = [EIGPlanner() for _ in views]
        rng = np.random.default_rng(0)
        plan_team(planners, views, rng)  # warm the caches as in an episode
        for s, v in zip(singles, views, strict=True):
            s.plan(v, rng)
        for _ in range(a.reps):
            t0 = time.process_time()
            plan_team(planners, views, rng)
            team_ms.append((time.process_time() - t0) * 1e3)
            t0 = time.process_time()
            plan_team(planners, views, rng, coordinated=False)
            ind_ms.append((time.process_time() - t0) * 1e3)
            for s, v in zip(singles, views, strict=True):
                t1 = time.process_time()
                s.plan(v, rng)
                one_ms.append((time.process_time() - t1) * 1e3)
    tm, om = statistics.median(team_ms), statistics.median(one_ms)
    print(f"K = {a.robots}, H = 5, {a.seeds} states x {a.reps} reps (paper preset)")
    print(f"independent team plan: median {statistics.median(ind_ms):.2f} ms")
    print(f"single-robot plan: median {om:.2f} ms CPU")
    print(f"coordinated team plan: median {tm:.2f} ms = {tm / om:.2f}x (target <= 4x)")


if __name__ == "__main__":
    main()
