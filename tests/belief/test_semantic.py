"""Semantic identity belief (paper §III-C, eq. 7–12): hand cases, a reference, properties."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vlmsearch.belief import BeliefError, SemanticBelief
from vlmsearch.belief.identity import (
    EPS_MU,
    compatibility,
    compatibility_from_log_evidence,
    fused_distribution,
    identity_posterior_batch,
    semantic_entropy_batch,
)
from vlmsearch.belief.reliability import as_reliability
from vlmsearch.belief.semantic import EPS_Q, fuse_log_evidence, identity_posterior, semantic_entropy
from vlmsearch.errors import ConfigError, DescriptionError
from vlmsearch.world.attributes import PAPER_VOCABULARY, Description, parse_description

VOCAB = PAPER_VOCABULARY  # color (red, blue, green), shape (triangle, circle, square), pattern
RED_TRIANGLE = parse_description("red triangle", VOCAB)


# -- an independent, straightforward reimplementation of eq. 7-12 -------------------------


def ref_fuse(observations: Sequence[tuple[Sequence[float], float]], k: int) -> list[float]:
    lam = [0.0] * k
    for q, w in observations:
        for v in range(k):
            lam[v] += w * math.log(max(q[v], 1e-4))
    return lam


def ref_softmax(lam: Sequence[float]) -> list[float]:
    m = max(lam)
    e = [math.exp(x - m) for x in lam]
    s = sum(e)
    return [x / s for x in e]


def ref_mu(p_desired: Sequence[float]) -> float:
    mu = 1.0
    for x in p_desired:
        mu *= x
    return min(max(mu, 1e-6), 1.0 - 1e-6)


def ref_posterior(mus: Sequence[float], n: int) -> tuple[list[float], float]:
    odds = [min(max(m, 1e-6), 1 - 1e-6) / (1 - min(max(m, 1e-6), 1 - 1e-6)) for m in mus]
    den = sum(odds) + (n - len(mus))
    return [o / den for o in odds], (n - len(mus)) / den


def ref_entropy(pis: Sequence[float], pi0: float, n: int) -> float:
    h = -sum(p * math.log2(p) for p in pis if p > 0)
    if len(pis) < n:
        if pi0 > 0:
            h -= pi0 * math.log2(pi0)
        h += pi0 * math.log2(n - len(pis))
    return h


# -- hand-computed cases -------------------------------------------------------------------


def test_eq7_fusion_hand_values() -> None:
    lam = fuse_log_evidence(np.zeros(3), np.array([0.7, 0.2, 0.1]), 0.5)
    # 0.5*ln 0.7 = -0.1783375, 0.5*ln 0.2 = -0.8047190, 0.5*ln 0.1 = -1.1512925
    np.testing.assert_allclose(lam, [-0.17833747196936622, -0.8047189562170501, -1.151292546497023])
    floored = fuse_log_evidence(np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0]), 1.0)
    # ln 1e-4 = -9.2103404
    np.testing.assert_allclose(floored, [1.0, 2.0 - 9.210340371976182, 3.0 - 9.210340371976182])
    assert math.log(EPS_Q) == pytest.approx(-9.210340371976182)


def test_eq7_zero_weight_is_exact_identity() -> None:
    lam = np.array([0.3, -1.7, 2.5])
    out = fuse_log_evidence(lam, np.array([0.0, 0.0, 1.0]), 0.0)
    np.testing.assert_array_equal(out, lam)
    assert out is not lam
    out_arr = fuse_log_evidence(lam[None, :], np.array([[0.0, 0.0, 1.0]]), np.array([0.0]))
    np.testing.assert_array_equal(out_arr[0], lam)


def test_eq8_softmax_hand_values() -> None:
    # softmax(0.5 ln q) = sqrt(q)/sum sqrt(q): sqrt = (0.836660, 0.447214, 0.316228), sum 1.600101
    p = fused_distribution(fuse_log_evidence(np.zeros(3), np.array([0.7, 0.2, 0.1]), 0.5))
    s = math.sqrt(0.7) + math.sqrt(0.2) + math.sqrt(0.1)
    np.testing.assert_allclose(p, [math.sqrt(0.7) / s, math.sqrt(0.2) / s, math.sqrt(0.1) / s])
    np.testing.assert_allclose(p, [0.5228794, 0.2794908, 0.1976298], atol=1e-7)
    # stable for huge log-evidence
    np.testing.assert_allclose(
        fused_distribution(np.array([1000.0, 1000.0, -1000.0])), [0.5, 0.5, 0]
    )


def test_eq9_compatibility_hand_values() -> None:
    mu = compatibility(np.array([[0.8, 0.5], [1.0, 1.0], [0.0, 0.3]]))
    np.testing.assert_allclose(mu, [0.4, 1 - EPS_MU, EPS_MU])
    assert EPS_MU == 1e-6
    lam = [np.log(np.array([[0.8, 0.1, 0.1]])), np.log(np.array([[0.25, 0.5, 0.25]]))]
    np.testing.assert_allclose(compatibility_from_log_evidence(lam, [0, 1]), [0.4])


def test_eq10_11_posterior_hand_values() -> None:
    # mu = (0.5, 0.8) -> odds (1, 4); N = 4 -> den = 1 + 4 + 2 = 7
    pi, pi0 = identity_posterior(np.array([0.5, 0.8]), 4)
    np.testing.assert_allclose(pi, [1 / 7, 4 / 7])
    assert pi0 == pytest.approx(2 / 7)


def test_eq12_entropy_hand_values() -> None:
    # pi = (1/7, 4/7), pi0 = 2/7 over 2 undiscovered: same as entropy of (1/7, 4/7, 1/7, 1/7)
    # = 3/7 * log2 7 + 4/7 * log2(7/4) = 1.2031522 + 0.4613456 = 1.6644978
    h = semantic_entropy(np.array([1 / 7, 4 / 7]), 2 / 7, 4)
    assert h == pytest.approx(3 / 7 * math.log2(7) + 4 / 7 * math.log2(7 / 4), abs=1e-12)
    assert h == pytest.approx(1.6644977792004618, abs=1e-12)


def test_edge_cases_nt_zero_and_nt_n() -> None:
    pi, pi0 = identity_posterior(np.zeros(0), 5)
    assert pi.shape == (0,) and pi0 == 1.0
    assert semantic_entropy(pi, pi0, 5) == pytest.approx(math.log2(5))
    # N_t = N: no undiscovered hypothesis, last two terms of eq. 12 vanish
    pi, pi0 = identity_posterior(np.array([0.5, 0.5]), 2)
    np.testing.assert_allclose(pi, [0.5, 0.5])
    assert pi0 == 0.0
    assert semantic_entropy(pi, pi0, 2) == pytest.approx(1.0)
    assert semantic_entropy(np.array([1.0]), 0.0, 1) == 0.0
    # mu in {0, 1}: clipped, finite
    pi, pi0 = identity_posterior(np.array([0.0, 1.0, 1.0]), 3)
    assert np.all(np.isfinite(pi)) and pi0 == 0.0
    np.testing.assert_allclose(pi, [1e-12, 0.5, 0.5], atol=1e-11)


def test_pure_function_errors() -> None:
    with pytest.raises(BeliefError):
        identity_posterior(np.array([0.5, 0.5, 0.5]), 2)  # N_t > N
    with pytest.raises(BeliefError):
        identity_posterior(np.array([[0.5]]), 2)
    with pytest.raises(BeliefError):
        identity_posterior(np.array([np.nan]), 2)
    with pytest.raises(BeliefError):
        identity_posterior(np.array([0.5]), 0)
    with pytest.raises(BeliefError):
        semantic_entropy(np.array([0.5, 0.5]), 0.0, 1)
    with pytest.raises(BeliefError):
        identity_posterior_batch(np.full((2, 3), 0.5), 2)
    with pytest.raises(BeliefError):
        identity_posterior_batch(np.full((2, 3), 0.5), 5, n_discovered=np.array([1, 4]))
    with pytest.raises(BeliefError):
        semantic_entropy_batch(np.full((2, 3), 0.2), np.full(3, 0.4), 5)
    with pytest.raises(BeliefError):
        compatibility_from_log_evidence([np.zeros(3)], [0, 1])


# -- agreement with the reference on random inputs ----------------------------------------


def test_pure_functions_match_reference_random() -> None:
    rng = np.random.default_rng(42)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        n_t = int(rng.integers(0, n + 1))
        n_attr = int(rng.integers(1, 4))
        p_des = rng.random((n_t, n_attr))
        if n_t and rng.random() < 0.3:
            p_des[rng.integers(n_t)] = rng.choice([0.0, 1.0])
        mu = compatibility(p_des)
        mu_ref = [ref_mu(row) for row in p_des.tolist()]
        np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-12)
        pi, pi0 = identity_posterior(mu, n)
        pi_ref, pi0_ref = ref_posterior(mu_ref, n)
        np.testing.assert_allclose(pi, pi_ref, atol=1e-12)
        assert pi0 == pytest.approx(pi0_ref, abs=1e-12)
        assert semantic_entropy(pi, pi0, n) == pytest.approx(
            ref_entropy(pi_ref, pi0_ref, n), abs=1e-9
        )


def test_belief_matches_reference_random_episode() -> None:
    rng = np.random.default_rng(3)
    n = 6
    weights = {"color": 0.9, "shape": 0.6, "pattern": 0.3}
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, n, reliability=lambda a, q: weights[a] * q)
    obs: dict[int, dict[str, list[tuple[list[float], float]]]] = {}
    for _ in range(40):
        cid = int(rng.integers(0, n))
        quality = float(rng.uniform(0.2, 1.0))
        dists = {}
        for fam in VOCAB:
            if rng.random() < 0.8:
                q = rng.dirichlet(np.ones(fam.k))
                if rng.random() < 0.2:
                    q[rng.integers(fam.k)] = 0.0
                    q /= q.sum()
                dists[fam.name] = q
                obs.setdefault(cid, {}).setdefault(fam.name, []).append(
                    (q.tolist(), weights[fam.name] * quality)
                )
        obs.setdefault(cid, {})
        belief.update(cid, dists, quality)
    ids, pi, pi0 = belief.posterior()
    assert set(ids) == set(obs)
    desired = RED_TRIANGLE.as_dict()
    mus = []
    for cid in ids:
        p_des = []
        for a, value in desired.items():
            k = VOCAB[a].k
            p = ref_softmax(ref_fuse(obs[cid].get(a, []), k))
            p_des.append(p[VOCAB[a].index(value)])
        for fam in VOCAB:
            p = ref_softmax(ref_fuse(obs[cid].get(fam.name, []), fam.k))
            np.testing.assert_allclose(belief.fused(cid)[fam.name], p, atol=1e-12)
        mus.append(ref_mu(p_des))
    np.testing.assert_allclose(belief.compatibilities(), mus, atol=1e-12)
    pi_ref, pi0_ref = ref_posterior(mus, n)
    np.testing.assert_allclose(pi, pi_ref, atol=1e-9)
    assert pi0 == pytest.approx(pi0_ref, abs=1e-9)
    assert belief.entropy() == pytest.approx(ref_entropy(pi_ref, pi0_ref, n), abs=1e-9)


# -- properties ---------------------------------------------------------------------------

mu_values = st.one_of(st.sampled_from([0.0, 1.0, 0.5, EPS_MU]), st.floats(0.0, 1.0))


@st.composite
def mu_and_n(draw: st.DrawFn) -> tuple[np.ndarray, int]:
    n = draw(st.integers(1, 15))
    n_t = draw(st.integers(0, n))
    mu = draw(hnp.arrays(np.float64, n_t, elements=mu_values))
    return mu, n


@settings(max_examples=150, deadline=None)
@given(mu_and_n())
def test_posterior_is_a_distribution_and_entropy_bounded(case: tuple[np.ndarray, int]) -> None:
    mu, n = case
    pi, pi0 = identity_posterior(mu, n)
    assert np.all(np.isfinite(pi)) and math.isfinite(pi0)
    assert np.all((pi >= 0) & (pi <= 1)) and 0.0 <= pi0 <= 1.0
    assert float(pi.sum()) + pi0 == pytest.approx(1.0, abs=1e-12)
    if mu.size == n:
        assert pi0 == 0.0
    h = semantic_entropy(pi, pi0, n)
    assert math.isfinite(h)
    assert -1e-12 <= h <= math.log2(n) + 1e-9


@settings(max_examples=60, deadline=None)
@given(mu_and_n())
def test_undiscovered_equals_mu_half(case: tuple[np.ndarray, int]) -> None:
    """An undiscovered candidate acts like a discovered one with mu = 1/2 (odds 1)."""
    mu, n = case
    pi, pi0 = identity_posterior(mu, n)
    padded = np.concatenate([mu, np.full(n - mu.size, 0.5)])
    pi_full, pi0_full = identity_posterior(padded, n)
    assert pi0_full == 0.0
    np.testing.assert_allclose(pi_full[: mu.size], pi, atol=1e-12)
    assert float(pi_full[mu.size :].sum()) == pytest.approx(pi0, abs=1e-12)
    assert semantic_entropy(pi_full, pi0_full, n) == pytest.approx(
        semantic_entropy(pi, pi0, n), abs=1e-9
    )


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 12),
    b=st.integers(1, 6),
    data=st.data(),
)
def test_batch_matches_single(n: int, b: int, data: st.DataObject) -> None:
    width = data.draw(st.integers(0, n))
    mu = data.draw(hnp.arrays(np.float64, (b, width), elements=mu_values))
    pi, pi0 = identity_posterior_batch(mu, n)
    h = semantic_entropy_batch(pi, pi0, n)
    nd = data.draw(hnp.arrays(np.int64, b, elements=st.integers(0, width)))
    pi_m, pi0_m = identity_posterior_batch(mu, n, n_discovered=nd)
    h_m = semantic_entropy_batch(pi_m, pi0_m, n, n_discovered=nd)
    for r in range(b):
        p1, p01 = identity_posterior(mu[r], n)
        np.testing.assert_allclose(pi[r], p1, atol=1e-14)
        assert pi0[r] == pytest.approx(p01, abs=1e-14)
        assert h[r] == pytest.approx(semantic_entropy(p1, p01, n), abs=1e-12)
        k = int(nd[r])
        p2, p02 = identity_posterior(mu[r, :k], n)
        np.testing.assert_allclose(pi_m[r, :k], p2, atol=1e-14)
        assert np.all(pi_m[r, k:] == 0.0)
        assert pi0_m[r] == pytest.approx(p02, abs=1e-14)
        assert h_m[r] == pytest.approx(semantic_entropy(p2, p02, n), abs=1e-12)


distributions3 = (
    hnp.arrays(np.float64, 3, elements=st.one_of(st.just(0.0), st.floats(0.0, 1.0)))
    .filter(lambda q: q.sum() > 0.1)
    .map(lambda q: q / q.sum())
)


@settings(max_examples=40, deadline=None)
@given(
    obs=st.lists(
        st.tuples(st.integers(0, 3), distributions3, distributions3, st.floats(0.0, 1.0)),
        min_size=1,
        max_size=8,
    ),
    seed=st.integers(0, 2**16),
)
def test_fusion_order_does_not_matter(
    obs: list[tuple[int, np.ndarray, np.ndarray, float]], seed: int
) -> None:
    def run(order: Sequence[int]) -> SemanticBelief:
        belief = SemanticBelief(VOCAB, RED_TRIANGLE, 5, reliability=lambda a, q: q)
        for c in range(4):
            belief.add_candidate(c)  # fix the discovery order
        for i in order:
            cid, qc, qs, quality = obs[i]
            belief.update(cid, {"color": qc, "shape": qs}, quality)
        return belief

    a = run(range(len(obs)))
    b = run(np.random.default_rng(seed).permutation(len(obs)).tolist())
    for c in range(4):
        for attr, lam in a.log_evidence(c).items():
            np.testing.assert_allclose(b.log_evidence(c)[attr], lam, atol=1e-12)
    np.testing.assert_allclose(b.posterior()[1], a.posterior()[1], atol=1e-12)
    assert b.entropy() == pytest.approx(a.entropy(), abs=1e-9)
    assert np.all(np.isfinite(a.posterior()[1]))


@settings(max_examples=40, deadline=None)
@given(
    lam=hnp.arrays(np.float64, (4, 3), elements=st.floats(-30, 30)),
    q=distributions3,
)
def test_zero_weight_leaves_belief_exactly_unchanged(lam: np.ndarray, q: np.ndarray) -> None:
    weight = {"w": 1.0}
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 6, reliability=lambda a, _q: weight["w"])
    for c in range(4):
        belief.update(c, {"color": np.exp(lam[c]) / np.exp(lam[c]).sum()}, 1.0)
    before = {c: belief.log_evidence(c) for c in range(4)}
    _, pi_before, pi0_before = belief.posterior()
    h_before = belief.entropy()
    weight["w"] = 0.0
    for c in range(4):
        belief.update(c, {"color": q, "shape": q, "pattern": q}, 0.3)
    for c in range(4):
        for attr, arr in belief.log_evidence(c).items():
            np.testing.assert_array_equal(arr, before[c][attr])
    _, pi_after, pi0_after = belief.posterior()
    np.testing.assert_array_equal(pi_after, pi_before)
    assert pi0_after == pi0_before and belief.entropy() == h_before


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(2, 20),
    q_true=st.floats(0.4, 0.99),
    w=st.floats(0.5, 1.0),
    n_seen=st.integers(1, 5),
)
def test_repeated_consistent_evidence_converges(
    n: int, q_true: float, w: float, n_seen: int
) -> None:
    n_seen = min(n_seen, n)
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, n, reliability=w)
    rest = (1 - q_true) / 2
    match = {"color": [q_true, rest, rest], "shape": [q_true, rest, rest]}
    other = {"color": [rest, q_true, rest], "shape": [rest, rest, q_true]}
    for c in range(1, n_seen):
        belief.update(c, other, 1.0)
    for _ in range(60):
        belief.update(0, match, 1.0)
    cid, prob = belief.map_estimate()
    assert cid == 0 and prob > 0.95


# -- the SemanticBelief holder ------------------------------------------------------------


def test_new_candidate_is_uniform_and_prior_posterior() -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 4)
    assert belief.n_discovered == 0
    assert belief.map_estimate() == (None, 0.0)
    assert belief.entropy() == pytest.approx(2.0)  # log2 4
    assert belief.add_candidate("a") == 0
    assert belief.add_candidate("a") == 0  # idempotent
    np.testing.assert_allclose(belief.fused("a")["color"], [1 / 3] * 3)
    # mu = 1/9, odds 1/8; den = 1/8 + 3
    ids, pi, pi0 = belief.posterior()
    assert ids == ("a",)
    np.testing.assert_allclose(pi, [(1 / 8) / (1 / 8 + 3)])
    assert pi0 == pytest.approx(3 / (1 / 8 + 3))


def test_update_hand_values_and_described_state() -> None:
    belief = SemanticBelief(
        VOCAB, RED_TRIANGLE, 3, reliability={"color": 1.0, "shape": 0.5, "pattern": 1.0}
    )
    belief.update(7, {"color": [0.8, 0.1, 0.1], "shape": [0.25, 0.5, 0.25]}, 1.0)
    # color p = q (w=1): 0.8; shape p = sqrt(q)/sum: 0.5/(0.5+0.70711+0.5) = 0.292893
    p_shape = 0.5 / (0.5 + math.sqrt(0.5) + 0.5)
    assert belief.compatibilities()[0] == pytest.approx(0.8 * p_shape)
    assert belief.described_attributes == ("color", "shape")
    assert belief.described_targets == (0, 0)
    lam = belief.described_log_evidence()
    assert len(lam) == 2 and lam[0].shape == (1, 3) and lam[1].shape == (1, 3)
    with pytest.raises(ValueError):
        lam[0][0, 0] = 1.0
    np.testing.assert_allclose(lam[0][0], np.log([0.8, 0.1, 0.1]))
    assert belief.observation_counts().tolist() == [1]


def test_undescribed_attributes_accumulate_but_do_not_enter_mu() -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 3)
    belief.update(0, {"color": [0.6, 0.2, 0.2]}, 1.0)
    mu = belief.compatibilities().copy()
    belief.update(0, {"pattern": [0.0, 0.0, 1.0]}, 1.0)
    np.testing.assert_array_equal(belief.compatibilities(), mu)
    assert belief.fused(0)["pattern"][2] > 0.99


def test_map_estimate_and_copy_independence() -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 5)
    belief.update("x", {"color": [0.1, 0.8, 0.1]}, 1.0)
    belief.update("y", {"color": [0.9, 0.05, 0.05], "shape": [0.9, 0.05, 0.05]}, 1.0)
    cid, prob = belief.map_estimate()
    assert cid == "y"
    assert prob == pytest.approx(float(belief.posterior()[1][1]))
    clone = belief.copy()
    clone.update("z", {"color": [1.0, 0.0, 0.0]}, 1.0)
    clone.update("y", {"color": [0.0, 1.0, 0.0]}, 1.0)
    assert belief.n_discovered == 2 and clone.n_discovered == 3
    assert belief.map_estimate() == (cid, prob)


def test_small_sum_drift_is_renormalized() -> None:
    a = SemanticBelief(VOCAB, RED_TRIANGLE, 2)
    b = SemanticBelief(VOCAB, RED_TRIANGLE, 2)
    a.update(0, {"color": [0.5, 0.3, 0.2005]}, 1.0)
    b.update(0, {"color": np.array([0.5, 0.3, 0.2005]) / 1.0005}, 1.0)
    np.testing.assert_allclose(a.log_evidence(0)["color"], b.log_evidence(0)["color"])


@pytest.mark.parametrize(
    "dists",
    [
        {"size": [0.5, 0.5]},  # unknown attribute
        {"color": [0.5, 0.5]},  # wrong length
        {"color": [[0.2, 0.3, 0.5]]},  # not 1-D
        {"color": [np.nan, 0.5, 0.5]},
        {"color": [np.inf, 0.0, 0.0]},
        {"color": [-0.1, 0.6, 0.5]},
        {"color": [0.2, 0.2, 0.2]},  # sums to 0.6
        {"color": ["a", "b", "c"]},
        {"shape": [1.0, 0.0, 0.0], "color": [0.5, 0.5]},  # one bad entry: nothing fused
    ],
)
def test_bad_distributions_raise_and_leave_belief_untouched(dists: dict[str, object]) -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 3)
    belief.update(0, {"shape": [0.2, 0.3, 0.5]}, 1.0)
    before = belief.log_evidence(0)
    with pytest.raises(BeliefError):
        belief.update(0, dists, 1.0)  # type: ignore[arg-type]
    with pytest.raises(BeliefError):
        belief.update(1, dists, 1.0)  # type: ignore[arg-type]
    assert belief.n_discovered == 1
    for attr, lam in belief.log_evidence(0).items():
        np.testing.assert_array_equal(lam, before[attr])


def test_too_many_candidates_and_unknown_ids() -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 2)
    belief.add_candidate(0)
    belief.update(1, {"color": [1, 0, 0]}, 1.0)
    with pytest.raises(BeliefError):
        belief.add_candidate(2)
    with pytest.raises(BeliefError):
        belief.update(2, {"color": [1, 0, 0]}, 1.0)
    with pytest.raises(BeliefError):
        belief.fused("nope")
    with pytest.raises(BeliefError):
        belief.add_candidate(["unhashable"])  # type: ignore[arg-type]
    assert belief.candidate_ids == (0, 1)


def test_reliability_validation() -> None:
    assert as_reliability(0.25)("color", 0.1) == 0.25
    assert as_reliability({"color": 0.5})("color", 0.9) == 0.5
    fn = as_reliability(lambda a, q: q)
    assert fn("shape", 0.3) == 0.3
    for bad in (1.5, -0.1, float("nan"), True, "high"):
        with pytest.raises(ConfigError):
            as_reliability(bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        as_reliability({"color": 2.0})
    with pytest.raises(ConfigError):
        SemanticBelief(VOCAB, RED_TRIANGLE, 3, reliability={"color": 0.5})  # missing attrs
    with pytest.raises(BeliefError):
        fn("shape", 1.2)
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 3, reliability=lambda a, q: float("nan"))
    with pytest.raises(BeliefError):
        belief.update(0, {"color": [1, 0, 0]}, 1.0)
    assert belief.n_discovered == 0


def test_bad_construction() -> None:
    with pytest.raises(ConfigError):
        SemanticBelief(VOCAB, RED_TRIANGLE, 0)
    with pytest.raises(ConfigError):
        SemanticBelief(VOCAB, RED_TRIANGLE, 2.5)  # type: ignore[arg-type]
    with pytest.raises(DescriptionError):
        SemanticBelief(VOCAB, Description((("color", "purple"),)), 3)


# -- hypothetical updates for the planner ---------------------------------------------------


def _seeded_belief() -> SemanticBelief:
    belief = SemanticBelief(
        VOCAB, RED_TRIANGLE, 5, reliability=lambda a, q: {"color": 0.9, "shape": 0.7}.get(a, 1) * q
    )
    belief.update("a", {"color": [0.6, 0.3, 0.1], "shape": [0.3, 0.4, 0.3]}, 0.8)
    belief.update("b", {"color": [0.2, 0.5, 0.3], "shape": [0.7, 0.2, 0.1]}, 0.5)
    return belief


def test_posterior_if_matches_real_updates_without_mutating() -> None:
    belief = _seeded_belief()
    rng = np.random.default_rng(5)
    s = 7
    q_a = rng.dirichlet(np.ones(3), size=s)
    q_new = rng.dirichlet(np.ones(3), size=s)
    q_pat = rng.dirichlet(np.ones(3))
    snapshot = belief.posterior()
    ids, pi, pi0 = belief.posterior_if(
        {"a": {"shape": q_a, "pattern": q_pat}, "new": {"color": q_new, "shape": q_new}},
        quality={"a": 0.9, "new": 0.4},
    )
    assert ids == ("a", "b", "new")
    assert pi.shape == (s, 3) and pi0.shape == (s,)
    h = belief.entropy_if(
        {"a": {"shape": q_a}, "new": {"color": q_new, "shape": q_new}},
        quality={"a": 0.9, "new": 0.4},
    )
    for r in range(s):
        real = belief.copy()
        real.update("a", {"shape": q_a[r], "pattern": q_pat}, 0.9)
        real.update("new", {"color": q_new[r], "shape": q_new[r]}, 0.4)
        r_ids, r_pi, r_pi0 = real.posterior()
        assert r_ids == ids
        np.testing.assert_allclose(pi[r], r_pi, atol=1e-12)
        assert pi0[r] == pytest.approx(r_pi0, abs=1e-12)
        assert h[r] == pytest.approx(real.entropy(), abs=1e-12)
    after = belief.posterior()
    assert after[0] == snapshot[0]
    np.testing.assert_array_equal(after[1], snapshot[1])
    # no updates: the current posterior, S = 1
    _, pi_now, pi0_now = belief.posterior_if({})
    np.testing.assert_allclose(pi_now[0], snapshot[1])
    assert pi0_now[0] == pytest.approx(snapshot[2])


def test_planner_recipe_from_module_docstring() -> None:
    belief = _seeded_belief()
    rng = np.random.default_rng(9)
    s, j, w = 50, 1, 0.63
    q_s = rng.dirichlet(np.ones(3), size=s)
    lam = belief.described_log_evidence()
    lam_j = [fuse_log_evidence(lam[0][j], q_s, w), np.broadcast_to(lam[1][j], (s, 3))]
    mu = np.broadcast_to(belief.compatibilities(), (s, belief.n_discovered)).copy()
    mu[:, j] = compatibility_from_log_evidence(lam_j, belief.described_targets)
    pi, pi0 = identity_posterior_batch(mu, belief.n_total)
    h = semantic_entropy_batch(pi, pi0, belief.n_total)
    # the seeded belief weighs colour 0.9 * quality: quality 0.7 gives the same w = 0.63
    h_ref = belief.entropy_if({"b": {"color": q_s}}, quality=0.7)
    np.testing.assert_allclose(h, h_ref, atol=1e-12)
    assert np.all(h >= 0) and np.all(h <= math.log2(5) + 1e-9)


def test_posterior_if_rejects_too_many_discoveries() -> None:
    belief = SemanticBelief(VOCAB, RED_TRIANGLE, 2)
    belief.add_candidate(0)
    with pytest.raises(BeliefError):
        belief.posterior_if({1: {"color": [1, 0, 0]}, 2: {"color": [1, 0, 0]}})
    with pytest.raises(BeliefError):
        belief.posterior_if({0: {"size": [1, 0]}})
