"""The unknown-count posterior (belief.count): the paper's eq. 10–12 as its point-mass case,
the mixture against direct enumeration over N, and the count law against brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from vlmsearch.belief.count import (
    CountPrior,
    Undiscovered,
    count_posterior,
    count_weights,
    identity_posterior_mixture,
    make_count_prior,
    poisson_binomial,
    semantic_entropy_mixture,
    undiscovered_mass,
)
from vlmsearch.belief.errors import BeliefError
from vlmsearch.belief.identity import identity_posterior_from_odds, semantic_entropy
from vlmsearch.belief.spatial import bernoulli_update
from vlmsearch.errors import ConfigError


def _odds(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.exp(rng.normal(0.0, 2.0, n))


@pytest.mark.parametrize("n_total,n_t", [(10, 0), (10, 3), (10, 10), (6, 5), (1, 1), (14, 9)])
def test_point_mass_is_eq_10_to_12(n_total: int, n_t: int) -> None:
    rng = np.random.default_rng(n_total * 31 + n_t)
    o = _odds(rng, n_t)
    p_open = rng.uniform(0.0, 0.2, 40)
    for prior in (CountPrior.point(n_total), make_count_prior(f"uniform:{n_total},{n_total}", 400)):
        block = undiscovered_mass(prior, p_open, n_t, 0.025, 400)
        assert block == Undiscovered.point(n_total - n_t)
        pi, pi0 = identity_posterior_mixture(o, block)
        ref_pi, ref_pi0 = identity_posterior_from_odds(o, n_total)
        np.testing.assert_allclose(pi, ref_pi, rtol=0, atol=1e-12)
        assert abs(pi0 - ref_pi0) <= 1e-12
        h = semantic_entropy_mixture(pi, pi0, block)
        assert abs(h - semantic_entropy(ref_pi, ref_pi0, n_total)) <= 1e-12


def _direct(o: np.ndarray, n: np.ndarray, p_sp: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Eq. C2-C4 by enumeration: per-N eq. 10-12, mixed over p(N | Z), identity entropy."""
    n_t = o.size
    w = count_weights(o, n, p_sp)
    pi = np.zeros(n_t)
    pi0 = 0.0
    h_empty = 0.0  # −Σ_N Σ_slot p(∅, N, slot) log2 p(∅, N, slot)
    for nn, wn in zip(n, w, strict=True):
        z = o.sum() + (nn - n_t)
        pi += wn * o / z
        p_empty = wn * (nn - n_t) / z
        pi0 += p_empty
        if nn > n_t and p_empty > 0:
            h_empty -= p_empty * math.log2(p_empty / (nn - n_t))
    h = -sum(p * math.log2(p) for p in pi if p > 0) + h_empty
    return pi, pi0, h


@pytest.mark.parametrize("seed", range(6))
def test_mixture_equals_enumeration_over_n(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_t = int(rng.integers(0, 6))
    o = _odds(rng, n_t)
    n = np.arange(max(n_t, 1), 16)
    p_sp = rng.dirichlet(np.ones(n.size))
    q = p_sp / n
    q /= q.sum()
    mm = (n - n_t).astype(float)
    m = float((q * mm).sum())
    c = float((q * mm * np.log(q)).sum())
    block = Undiscovered(m, c, 0.0, 0.0)
    pi, pi0 = identity_posterior_mixture(o, block)
    ref_pi, ref_pi0, ref_h = _direct(o, n, p_sp)
    np.testing.assert_allclose(pi, ref_pi, rtol=1e-12, atol=1e-14)
    assert pi0 == pytest.approx(ref_pi0, rel=1e-12)
    assert semantic_entropy_mixture(pi, pi0, block) == pytest.approx(ref_h, rel=1e-12)
    assert c <= 0.0


def test_poisson_binomial_matches_dp() -> None:
    rng = np.random.default_rng(3)
    p = np.concatenate([rng.uniform(0, 1, 12), np.full(30, 0.025), [1.0, 0.0]])
    ref = np.zeros(p.size + 1)
    ref[0] = 1.0
    for pc in p:
        ref = np.concatenate([ref[:1] * (1 - pc), ref[1:] * (1 - pc) + ref[:-1] * pc])
    np.testing.assert_allclose(poisson_binomial(p, p.size), ref, atol=1e-14)
    np.testing.assert_allclose(poisson_binomial(p, 5), ref[:6], atol=1e-14)


def test_count_posterior_is_bayes_on_a_tiny_grid() -> None:
    """(C1) against enumerating every placement of N objects in 5 cells, with detections."""
    n_cells, p_d, p_fa = 5, 0.7, 0.1
    prior = make_count_prior("uniform:1,4", n_cells)
    rho0 = prior.mean / n_cells
    looks = [(0, True), (1, False), (1, False), (2, True), (3, False)]  # (cell, detected)
    discovered = [0]  # an object seen at cell 0
    p = np.full(n_cells, rho0)
    for cell, det in looks:
        p[cell] = bernoulli_update(p[cell], det, p_d, p_fa)
    p_open = p.copy()
    p_open[discovered] = 0.0
    pb = poisson_binomial(p_open, prior.n_max)
    n, post = count_posterior(prior, pb, len(discovered), rho0, n_cells)
    # brute force: N uniform, then a uniform placement of N objects in distinct cells
    ref = {}
    for nn in prior.support:
        total = 0.0
        configs = list(itertools.combinations(range(n_cells), int(nn)))
        for occ in configs:
            if not set(discovered) <= set(occ):
                continue
            like = 1.0
            for cell, det in looks:
                pd_ = p_d if cell in occ else p_fa
                like *= pd_ if det else 1 - pd_
            total += like / len(configs)
        ref[int(nn)] = total / prior.support.size
    z = sum(ref.values())
    np.testing.assert_allclose(post, [ref[int(k)] / z for k in n], rtol=1e-10)


def test_no_data_gives_the_prior_and_a_discovery_size_biases_it() -> None:
    prior = make_count_prior("poisson:10", 400)
    rho0 = prior.mean / 400
    pb = poisson_binomial(np.full(400, rho0), prior.n_max)
    n, post = count_posterior(prior, pb, 0, rho0, 400)
    np.testing.assert_allclose(post, np.exp(prior.log_prob), rtol=1e-9, atol=1e-15)
    block = undiscovered_mass(prior, np.full(400, rho0), 0, rho0, 400)
    assert block.m == pytest.approx(float((np.exp(prior.log_prob) / n).sum() ** -1), rel=1e-9)
    assert block.m_next > block.m - 1.0  # one found: more are likely (size bias)


def test_explored_empty_grid_leaves_little_undiscovered() -> None:
    prior = make_count_prior("uniform:1,20", 400)
    rho0 = prior.mean / 400
    p = np.full(400, 1e-4)  # everywhere looked at, nothing seen
    block = undiscovered_mass(prior, p, 6, rho0, 400)
    assert block.m < 0.1
    wide = undiscovered_mass(prior, np.full(400, rho0), 6, rho0, 400)
    assert wide.m > 3.0


def test_support_that_cannot_hold_the_discovered_count_raises() -> None:
    prior = make_count_prior("uniform:2,5", 100)
    with pytest.raises(BeliefError, match="exceed the count prior"):
        undiscovered_mass(prior, np.full(100, 0.03), 6, 0.035, 100)


@pytest.mark.parametrize(
    "spec", ["poisson:0", "poisson:-3", "uniform:5,2", "uniform:0,4", "normal:3", "uniform:a,b"]
)
def test_bad_count_priors(spec: str) -> None:
    with pytest.raises(ConfigError):
        make_count_prior(spec, 400)
