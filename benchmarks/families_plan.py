"""Planner speed with more attribute families: one `eig` plan at H = 5, 3 x 3 vs 5 x 8.

Issue 31 target: one `eig` plan with 5 families x 8 values at most 2x today's (the paper's
3 families x 3 values) at H = 5, one core. The same mid-episode state of a real paper
episode (robot, occupancy belief, known candidates and the cells they were seen from) is
given three semantic beliefs: the episode's own (today), and for each vocabulary a belief
with the same candidates and the same number of answers each, drawn at random (Dirichlet)
— so only the vocabulary differs between the two timed rows. The description names every
family (the largest semantic term: every family enters mu).

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/families_plan.py [--n 300]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_planner import mid_episode_view, time_plans
from vlmsearch.belief import SemanticBelief
from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.config import VLMConfig, get_preset
from vlmsearch.episode import default_backend, run_episode
from vlmsearch.planning import AgentView, make_planner
from vlmsearch.world.attributes import PAPER_VOCABULARY, Description, get_vocabulary
from vlmsearch.world.vocabulary import AttributeFamily, Vocabulary


def vocabulary(n_families: int, k: int) -> Vocabulary:
    if (n_families, k) == (3, 3):
        return PAPER_VOCABULARY
    fams = tuple(
        AttributeFamily(f"family{i}", tuple(f"value{i}x{j}" for j in range(k)))
        for i in range(n_families)
    )
    return Vocabulary(f"{n_families}x{k}", fams)


def with_vocabulary(view: AgentView, vocab: Vocabulary, seed: int) -> AgentView:
    """`view` with a semantic belief over `vocab`: same candidates, same answer counts."""
    rng = np.random.default_rng(seed)
    model = default_observation_model(vocab, 0)
    desc = Description.from_mapping({f.name: f.values[0] for f in vocab}, vocab)
    old = view.semantic
    sem = SemanticBelief(vocab, desc, old.n_total, model.weight)
    for cell in old.candidate_ids:
        for _ in range(max(len(view.queried_from.get(cell, ())), 1)):
            answers = {f.name: rng.dirichlet(np.ones(f.k)) for f in vocab}
            sem.update(cell, answers, float(rng.uniform(0.2, 1.0)))
    return dataclasses.replace(view, semantic=sem, observation_model=model)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=8, help="whole episodes per vocabulary")
    args = ap.parse_args()
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    for seed, steps in ((3, 30), (3, 90)):
        base = mid_episode_view(get_preset("paper"), seed, steps)
        print(
            f"\nmid-episode view: seed {seed}, step {base.step}, "
            f"{base.semantic.n_discovered} candidates known"
        )
        print(
            "\n| plan (20x20, H=5, α=β=0.5) | median | p90 | vs 3x3 | after a new answer "
            "| vs 3x3 | first plan (tables built) | vs 3x3 |\n|---|---|---|---|---|---|---|---|"
        )
        medians: dict[str, tuple[float, float, float]] = {}
        rows = [("today: the episode's own belief (3 x 3)", base)]
        for nf, k in ((3, 3), (5, 8), (8, 8), (5, 16)):
            view = with_vocabulary(base, vocabulary(nf, k), 1)
            rows.append((f"{nf} families x {k} values", view))
        for label, view in rows:
            warm = time_plans(view, make_planner("eig", alpha=0.5, beta=0.5), args.n)
            cold = time_plans(
                view, make_planner("eig", alpha=0.5, beta=0.5), args.n, cold_semantic=True
            )
            first = np.empty(max(args.n // 10, 5))
            for i in range(first.size):  # a fresh planner: its gain tables are built first
                planner = make_planner("eig", alpha=0.5, beta=0.5)
                t0 = time.perf_counter()
                planner.plan(view, np.random.default_rng(i))
                first[i] = (time.perf_counter() - t0) * 1e3
            m = (float(np.median(warm)), float(np.median(cold)), float(np.median(first)))
            medians[label] = m
            ref = medians.get("3 families x 3 values")
            r = [f"{a / b:.2f}x" if ref else "-" for a, b in zip(m, ref or m, strict=True)]
            print(
                f"| {label} | {m[0]:.2f} ms | {np.percentile(warm, 90):.2f} ms | {r[0]} "
                f"| {m[1]:.2f} ms | {r[1]} | {m[2]:.1f} ms | {r[2]} |"
            )
    whole_episodes(args.episodes)


def whole_episodes(n_seeds: int) -> None:
    """Planning time per step of whole paper episodes (tables built once per episode)."""
    print(
        "\n| whole episodes, eig(.5,.5) | episodes | steps/episode | plan ms/step | "
        "first plan ms |\n|---|---|---|---|---|"
    )
    vlm = default_backend(VLMConfig())
    for vocab in ("paper", "paper4", "paper5"):
        preset = get_preset("paper").with_overrides(world={"vocabulary": vocab})
        res = [
            run_episode(preset, "eig", {"alpha": 0.5, "beta": 0.5}, s, backend=vlm)
            for s in range(n_seeds)
        ]
        steps = sum(r.steps for r in res)
        plan = sum(r.plan_ms_total for r in res)
        first = float(np.median([r.plan_ms_max for r in res]))
        print(
            f"| {vocab} ({len(get_vocabulary(vocab).families)} families) | {len(res)} | "
            f"{steps / len(res):.0f} | {plan / steps:.2f} | {first:.0f} (max) |"
        )


if __name__ == "__main__":
    main()
