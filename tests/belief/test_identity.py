"""The identity module (paper eq. 8–12 in odds space): O(1) updates, distributions, entropy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vlmsearch.belief import BeliefError
from vlmsearch.belief.identity import (
    EPS_MU,
    add_odds,
    compatibility_from_log_evidence,
    entropy_from_odds,
    identity_posterior,
    identity_posterior_from_odds,
    log_compatibility,
    log_fused_distribution,
    log_fused_value,
    log_partition,
    odds,
    odds_from_log_evidence,
    odds_sums,
    odds_sums_batch,
    posterior_from_odds_sums,
    replace_odds,
    semantic_entropy,
)

# Compatibilities kept inside [0.05, 0.95] (odds within [1/19, 19]) for the 1e-12 checks: the
# O(1) update computes Z − o_j + o', which cancels digits when one odds value dwarfs the rest
# (near the 1e6 clip the error grows to ~1e-4 bits), exactly as the planner's tables do.
moderate_mu = st.floats(0.05, 0.95)


@st.composite
def odds_case(draw: st.DrawFn) -> tuple[np.ndarray, int, np.ndarray]:
    """(odds of N_t >= 1 discovered candidates, N, hypothetical new odds (S,))."""
    n = draw(st.integers(1, 12))
    n_t = draw(st.integers(1, n))
    mu = draw(hnp.arrays(np.float64, n_t, elements=moderate_mu))
    mu_new = draw(hnp.arrays(np.float64, draw(st.integers(1, 6)), elements=moderate_mu))
    return odds(mu), n, odds(mu_new)


def direct_entropy(o: np.ndarray, n: int) -> float:
    """Eq. 12 straight from the odds, term by term (no scipy, no odds sums)."""
    den = float(o.sum()) + (n - o.size)
    h = -sum(p * math.log2(p) for p in (o / den).tolist() if p > 0)
    if o.size < n:
        p0 = (n - o.size) / den
        h += -p0 * math.log2(p0) + p0 * math.log2(n - o.size)
    return h


@settings(max_examples=200, deadline=None)
@given(odds_case(), st.data())
def test_replace_one_equals_full_recomputation(
    case: tuple[np.ndarray, int, np.ndarray], data: st.DataObject
) -> None:
    o, n, o_new = case
    j = data.draw(st.integers(0, o.size - 1))
    z, y = odds_sums(o, n)
    z2, y2 = replace_odds(z, y, o[j], o_new)
    h = entropy_from_odds(z2, y2)
    pi_j, pi0 = posterior_from_odds_sums(o_new, z2, n - o.size)
    for s, value in enumerate(o_new.tolist()):
        full = o.copy()
        full[j] = value
        pi_full, pi0_full = identity_posterior_from_odds(full, n)
        assert h[s] == pytest.approx(semantic_entropy(pi_full, pi0_full, n), abs=1e-12)
        assert pi_j[s] == pytest.approx(pi_full[j], abs=1e-12)
        assert pi0[s] == pytest.approx(pi0_full, abs=1e-12)
        others = posterior_from_odds_sums(np.delete(o, j), z2[s], n - o.size)[0]
        np.testing.assert_allclose(others, np.delete(pi_full, j), rtol=0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(odds_case())
def test_add_one_equals_full_recomputation(case: tuple[np.ndarray, int, np.ndarray]) -> None:
    o, n, o_new = case
    if o.size == n:  # room for one more discovery
        o = o[:-1]
    z, y = odds_sums(o, n)
    z2, y2 = add_odds(z, y, o_new)
    h = entropy_from_odds(z2, y2)
    pi_new, pi0 = posterior_from_odds_sums(o_new, z2, n - o.size - 1)
    for s, value in enumerate(o_new.tolist()):
        pi_full, pi0_full = identity_posterior_from_odds(np.append(o, value), n)
        assert h[s] == pytest.approx(semantic_entropy(pi_full, pi0_full, n), abs=1e-12)
        assert pi_new[s] == pytest.approx(pi_full[-1], abs=1e-12)
        assert pi0[s] == pytest.approx(pi0_full, abs=1e-12)


def test_replace_vectorized_over_candidates_and_hypotheses() -> None:
    """o_old (J,) against o_new (J, S1, S2): the planner's (candidate, k, bin) layout."""
    rng = np.random.default_rng(0)
    o = odds(rng.uniform(0.1, 0.9, 4))
    o_new = odds(rng.uniform(0.1, 0.9, (4, 3, 5)))
    z, y = odds_sums(o, 7)
    z2, y2 = replace_odds(z, y, o, o_new)
    assert z2.shape == y2.shape == (4, 3, 5)
    for j in range(4):
        zj, yj = replace_odds(z, y, o[j], o_new[j])
        np.testing.assert_array_equal(z2[j], zj)
        np.testing.assert_array_equal(y2[j], yj)


mu_any = st.one_of(st.sampled_from([0.0, 1.0, 0.5, EPS_MU]), st.floats(0.0, 1.0))


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 15), data=st.data())
def test_posterior_with_undiscovered_sums_to_one(n: int, data: st.DataObject) -> None:
    mu = data.draw(hnp.arrays(np.float64, data.draw(st.integers(0, n)), elements=mu_any))
    pi, pi0 = identity_posterior(mu, n)
    assert isinstance(pi0, float)
    assert math.fsum(pi.tolist()) + pi0 == pytest.approx(1.0, abs=1e-12)
    z, _ = odds_sums(odds(mu), n)
    pi_s, pi0_s = posterior_from_odds_sums(odds(mu), z, n - mu.size)
    np.testing.assert_allclose(pi_s, pi, rtol=0, atol=1e-15)
    assert float(pi0_s) == pytest.approx(pi0, abs=1e-15)


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 15), data=st.data())
def test_entropy_matches_direct_formula(n: int, data: st.DataObject) -> None:
    mu = data.draw(hnp.arrays(np.float64, data.draw(st.integers(0, n)), elements=mu_any))
    o = odds(mu)
    pi, pi0 = identity_posterior(mu, n)
    h_direct = direct_entropy(o, n)
    assert semantic_entropy(pi, pi0, n) == pytest.approx(h_direct, abs=1e-9)
    assert float(entropy_from_odds(*odds_sums(o, n))) == pytest.approx(h_direct, abs=1e-9)
    assert -1e-12 <= h_direct <= math.log2(n) + 1e-9


def test_entropy_hand_value_and_all_discovered_drops_undiscovered_terms() -> None:
    # odds (1, 4), N = 4: π = (1/7, 4/7), π∅ = 2/7 spread over 2 slots
    o = np.array([1.0, 4.0])
    h = 3 / 7 * math.log2(7) + 4 / 7 * math.log2(7 / 4)
    assert float(entropy_from_odds(*odds_sums(o, 4))) == pytest.approx(h, abs=1e-12)
    assert direct_entropy(o, 4) == pytest.approx(h, abs=1e-12)
    # N_t = N: π∅ = 0 and eq. 12 is the plain entropy of π, whatever π∅ is passed
    pi, pi0 = identity_posterior_from_odds(o, 2)
    assert pi0 == 0.0
    plain = -(0.2 * math.log2(0.2) + 0.8 * math.log2(0.8))
    assert semantic_entropy(pi, pi0, 2) == pytest.approx(plain, abs=1e-12)
    assert semantic_entropy(pi, 0.3, 2) == semantic_entropy(pi, pi0, 2)
    assert float(entropy_from_odds(*odds_sums(o, 2))) == pytest.approx(plain, abs=1e-12)
    # nothing discovered: log2 N
    assert float(entropy_from_odds(*odds_sums(np.zeros(0), 5))) == pytest.approx(math.log2(5))
    assert identity_posterior_from_odds(np.zeros(0), 5)[1] == 1.0


def test_odds_sums_batch_with_mask_matches_rows() -> None:
    rng = np.random.default_rng(1)
    o = odds(rng.uniform(0.05, 0.95, (6, 4)))
    mask = rng.random((6, 4)) < 0.6
    z, y = odds_sums_batch(o, 9, mask)
    z_all, y_all = odds_sums_batch(o, 9)
    for b in range(6):
        zb, yb = odds_sums(o[b][mask[b]], 9)
        assert z[b] == pytest.approx(zb, abs=1e-12) and y[b] == pytest.approx(yb, abs=1e-12)
        zb, yb = odds_sums(o[b], 9)
        assert z_all[b] == pytest.approx(zb, abs=1e-12)
        assert y_all[b] == pytest.approx(yb, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(lam=hnp.arrays(np.float64, (5, 4), elements=st.floats(-40, 40)), d=st.integers(0, 3))
def test_log_space_forms_agree(lam: np.ndarray, d: int) -> None:
    """Eq. 8 in log space: stacked, value-major, and the plain softmax agree."""
    log_p = log_fused_distribution(lam)
    np.testing.assert_allclose(np.exp(log_p).sum(axis=-1), 1.0, atol=1e-12)
    value_major = log_fused_value([lam[:, v] for v in range(4)], d)
    np.testing.assert_allclose(value_major, log_p[:, d], rtol=0, atol=1e-12)
    top = lam.max(axis=-1)
    ref = top + np.log(np.exp(lam - top[:, None]).sum(axis=-1))
    np.testing.assert_array_equal(log_partition(lam), ref)


def test_odds_from_log_evidence_is_bitwise_odds_of_compatibility() -> None:
    rng = np.random.default_rng(2)
    lam = [rng.normal(0, 3, (8, 3)), rng.normal(0, 3, (8, 4))]
    mu = compatibility_from_log_evidence(lam, [0, 2])
    np.testing.assert_array_equal(odds_from_log_evidence(lam, [0, 2]), odds(mu))
    assert np.all((mu >= EPS_MU) & (mu <= 1 - EPS_MU))
    assert log_compatibility([], []) == 0.0
    with pytest.raises(BeliefError):
        log_compatibility(lam, [0])
    with pytest.raises(BeliefError):
        odds(np.array([np.nan]))
    with pytest.raises(BeliefError):
        identity_posterior_from_odds(np.ones(3), 2)
    with pytest.raises(BeliefError):
        odds_sums_batch(np.ones(3), 4)


def test_belief_posterior_is_bitwise_the_odds_form() -> None:
    """`SemanticBelief.posterior` (what the agent's stopping rule reads) is eq. 10–11 of the
    planner's odds, bit for bit: belief, planner and agent share one computation."""
    from vlmsearch.belief import SemanticBelief
    from vlmsearch.world.attributes import PAPER_VOCABULARY, parse_description

    rng = np.random.default_rng(4)
    belief = SemanticBelief(
        PAPER_VOCABULARY, parse_description("red striped triangle", PAPER_VOCABULARY), 7, 0.8
    )
    for _ in range(25):
        cell = (int(rng.integers(3)), int(rng.integers(2)))
        belief.update(cell, {f.name: rng.dirichlet(np.ones(f.k)) for f in PAPER_VOCABULARY})
        ids, pi, pi0 = belief.posterior()
        o = odds_from_log_evidence(belief.described_log_evidence(), belief.described_targets)
        den = float(o.sum()) + (7 - len(ids))
        np.testing.assert_array_equal(pi, o / den)
        assert pi0 == (7 - len(ids)) / den
        assert all(isinstance(c, tuple) for c in ids)
