"""Behaviour on the paper preset with the embedded VLM (paired seeds, all deterministic).

The numbers these checks see are printed (run with ``-s``); the README's planner section
records them.
"""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.config import get_preset
from vlmsearch.episode import run_episode

#: Statistical checks over 20 paired episodes per planner: the slowest module of the suite.
pytestmark = pytest.mark.slow

PAPER = get_preset("wide-view")
SEEDS = range(20)


def _summary(planner: str, params: dict[str, float], seeds: range) -> dict[str, float]:
    rs = [run_episode(PAPER, planner, params, s) for s in seeds]
    return {
        "converged": float(np.mean([r.converged for r in rs])),
        "correct": float(np.mean([r.correct for r in rs])),
        "steps": float(np.mean([r.steps for r in rs])),
        "candidates": float(np.mean([r.candidates_discovered for r in rs])),
        "queries": float(np.mean([r.vlm_queries for r in rs])),
    }


@pytest.fixture(scope="module")
def results() -> dict[str, dict[str, float]]:
    conds = {
        "random": ("random", {}),
        "eig(1,0)": ("eig", {"alpha": 1.0, "beta": 0.0}),
        "eig(.5,.5)": ("eig", {"alpha": 0.5, "beta": 0.5}),
        "eig(0,1)": ("eig", {"alpha": 0.0, "beta": 1.0}),
    }
    out = {k: _summary(p, params, SEEDS) for k, (p, params) in conds.items()}
    print()
    for k, v in out.items():
        print(f"{k:11s} " + " ".join(f"{m} {x:.2f}" for m, x in v.items()))
    return out


def test_eig_converges_far_more_often_than_random(results) -> None:  # type: ignore[no-untyped-def]
    assert results["eig(.5,.5)"]["converged"] >= results["random"]["converged"] + 0.25
    assert results["eig(.5,.5)"]["steps"] < 0.5 * results["random"]["steps"]


def test_pure_identity_still_converges(results) -> None:  # type: ignore[no-untyped-def]
    """Semantic EIG values discovery through π(∅): (0, 1) must not park by one candidate."""
    assert results["eig(0,1)"]["converged"] >= 0.9
    assert results["eig(0,1)"]["candidates"] >= 3


def test_semantic_weight_saves_queries(results) -> None:  # type: ignore[no-untyped-def]
    """Paper §V-B: more semantic weight, fewer VLM queries and no more exploration."""
    assert results["eig(0,1)"]["queries"] < results["eig(1,0)"]["queries"]
    assert results["eig(0,1)"]["candidates"] <= results["eig(1,0)"]["candidates"]
    for k in ("eig(1,0)", "eig(.5,.5)", "eig(0,1)"):
        assert results[k]["correct"] >= 0.85 * results[k]["converged"]
