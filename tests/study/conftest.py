"""Fixtures of the study tests."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vlmsearch.study.conditions import PAPER_CONDITIONS


@pytest.fixture
def synthetic_trials() -> pd.DataFrame:
    return _trials()


def _trials() -> pd.DataFrame:
    """Two baselines and five EIG weightings on 20 shared seeds, seeded synthetic outcomes."""
    rng = np.random.default_rng(7)
    rows = []
    p_conv = {"random": 0.2, "coverage": 0.7}
    for c in PAPER_CONDITIONS:
        for i in range(20):
            conv = bool(rng.random() < p_conv.get(c.key, 0.9))
            corr = conv and bool(rng.random() < 0.95)
            rows.append({
                "condition": c.key, "trial": i, "seed": i, "converged": conv, "correct": corr,
                "failure_class": "correct" if corr else ("declared_distractor" if conv
                                                         else "timeout_target_seen"),
                "steps": int(rng.integers(20, 399)) if conv else 400,
                "candidates_discovered": int(rng.integers(3, 10)),
                "vlm_queries": int(rng.integers(5, 30)), "failed_queries": 0,
                "plan_ms_median": 1.0, "vlm_requests": 1, "prompt_tokens": 1,
                "completion_tokens": 1,
            })  # fmt: skip
    return pd.DataFrame(rows)
