"""Eq. 9 over a weighted description: P(c ≃ D) = Π_a Σ_v D_a(v) p^{j,a}(v), reducing to the
paper's product when every D_a is one value, in the belief and in the planner's EIG."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief
from vlmsearch.belief.identity import (
    compatibility,
    compatibility_from_log_evidence,
    description_compatibility,
    fused_distribution,
    log_compatibility,
    log_fused_value,
)
from vlmsearch.world.attributes import PAPER_VOCABULARY, parse_description

V = PAPER_VOCABULARY


def _one_hot(k: int, d: int) -> np.ndarray:
    e = np.zeros(k)
    e[d] = 1.0
    return e


@pytest.mark.parametrize("seed", range(20))
def test_reduces_to_the_paper_product_for_one_value_descriptions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ks = [int(k) for k in rng.integers(2, 7, size=int(rng.integers(1, 4)))]
    p = [rng.dirichlet(np.ones(k), size=5) for k in ks]
    d = [int(rng.integers(k)) for k in ks]
    paper = compatibility(np.stack([pa[:, da] for pa, da in zip(p, d, strict=True)], axis=-1))
    ours = description_compatibility(p, [_one_hot(k, da) for k, da in zip(ks, d, strict=True)])
    np.testing.assert_allclose(ours, paper, rtol=0, atol=1e-12)
    lam = [np.log(pa) + rng.normal(size=(5, 1)) for pa in p]  # Λ up to a constant per row
    weighted = [tuple(_one_hot(k, da)) for k, da in zip(ks, d, strict=True)]
    np.testing.assert_allclose(
        compatibility_from_log_evidence(lam, weighted),
        compatibility_from_log_evidence(lam, d),
        rtol=0,
        atol=1e-12,
    )


def test_weighted_compatibility_is_the_expected_acceptability() -> None:
    rng = np.random.default_rng(1)
    lam = [rng.normal(size=(4, 3)), rng.normal(size=(4, 3))]
    w = [(1.0, 0.25, 0.0), (0.0, 1.0, 1.0)]
    p = [fused_distribution(a) for a in lam]
    direct = (p[0] @ np.array(w[0])) * (p[1] @ np.array(w[1]))
    np.testing.assert_allclose(np.exp(log_compatibility(lam, w)), direct, rtol=1e-12)
    np.testing.assert_allclose(description_compatibility(p, w), direct, rtol=1e-12)
    values = [lam[0][:, v] for v in range(3)]
    np.testing.assert_allclose(np.exp(log_fused_value(values, w[0])), p[0] @ np.array(w[0]))


def test_semantic_belief_uses_the_weighted_description() -> None:
    desc = parse_description("a red or green thing that is not striped", V)
    sem = SemanticBelief(V, desc, 4)
    rng = np.random.default_rng(2)
    for cell in [(0, 0), (1, 1), (2, 2)]:
        sem.update(cell, {f.name: rng.dirichlet(np.ones(f.k)) for f in V})
    fused = [sem.fused(c) for c in sem.candidate_ids]
    want = [
        (f["color"] @ np.array([1.0, 0.0, 1.0])) * (f["pattern"] @ np.array([1.0, 0.0, 1.0]))
        for f in fused
    ]
    np.testing.assert_allclose(sem.compatibilities(), want, rtol=1e-12)
    assert sem.described_targets == ((1.0, 0.0, 1.0), (1.0, 0.0, 1.0))
    crisp = SemanticBelief(V, parse_description("the crimson stripy three-sided thing", V), 4)
    assert crisp.described_targets == (0, 0, 1)
