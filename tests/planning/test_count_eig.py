"""Semantic EIG under an unknown candidate count (belief.count): the point-mass block is the
paper's path, and the decomposition stays within the brute-force error budget."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief
from vlmsearch.belief.count import Undiscovered, make_count_prior, undiscovered_mass
from vlmsearch.belief.spatial import bernoulli_update
from vlmsearch.planning import SemanticState, enumerate_paths, semantic_eig_path
from vlmsearch.planning.semantic_eig import semantic_eig_reference
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.world import PAPER_VOCABULARY, parse_description

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)


def _belief(model, rng, n_total, n_known, shape=(6, 6), cells=None):  # type: ignore[no-untyped-def]
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight)
    cells = set() if cells is None else set(cells)
    while len(cells) < n_known:
        cells.add((int(rng.integers(shape[0])), int(rng.integers(shape[1]))))
    queried = {}
    for c in sorted(cells):
        for _ in range(int(rng.integers(1, 4))):
            dist = {f.name: rng.dirichlet(np.ones(f.k) * 1.5) for f in PAPER_VOCABULARY}
            sem.update(c, dist, float(rng.uniform(0, 1)))
        queried[c] = frozenset({c})
    return sem, queried


def test_point_mass_block_gives_the_paper_gains(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    gain = SemanticGainModel.create(
        obs_model, ("color", "shape", "pattern"), DESC_TARGETS, 4, np.random.default_rng(0)
    )
    for n_known in (0, 2, 4):
        sem, q = _belief(obs_model, rng, 7, n_known)
        plain = SemanticState.from_belief(sem, q)
        sem.undiscovered = Undiscovered.point(7 - n_known)
        mixed = SemanticState.from_belief(sem, q)
        assert mixed.undiscovered is not None
        for a, b in zip(gain.gains_by_answers(plain), gain.gains_by_answers(mixed), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert sem.entropy() == pytest.approx(SemanticBelief.entropy(_plain(sem)), abs=1e-12)


def _plain(sem: SemanticBelief) -> SemanticBelief:
    out = sem.copy()
    out.undiscovered = None
    return out


DESC_TARGETS = tuple(
    PAPER_VOCABULARY[a].index(v) for a, v in DESC.as_dict().items() if a in DESC.described
)


def _occupancy(rng, prior, shape=(6, 6)):  # type: ignore[no-untyped-def]
    """A map the agent could hold: ρ₀ = E[N]/N_g, then looks (p_d 0.6, p_fa 0.02) at a world
    of N ~ prior objects; detected objects are the discovered candidates (at most 2 kept,
    the others unseen so far), false alarms stay open."""
    n_cells = shape[0] * shape[1]
    rho0 = prior.mean / n_cells
    n = int(rng.choice(prior.support, p=np.exp(prior.log_prob)))
    occ = np.zeros(n_cells, dtype=bool)
    occ[rng.choice(n_cells, size=min(n, n_cells), replace=False)] = True
    p = np.full(n_cells, rho0)
    looked = rng.random(n_cells) < 0.5
    found: list[int] = []
    for _ in range(2):
        look = looked & (rng.random(n_cells) < 0.7)
        det = np.where(occ, rng.random(n_cells) < 0.6, rng.random(n_cells) < 0.02)
        found += [int(i) for i in np.flatnonzero(look & det & occ) if i not in found]
        p = np.where(look & ~(occ & det), bernoulli_update(p, det, 0.6, 0.02), p)
    known = [(i // shape[1], i % shape[1]) for i in found[:2]]
    for i in found[2:]:  # not imaged yet: back to the prior
        p[i] = rho0
    return p.reshape(shape), rho0, known


def _gaps(obs_model, spec, side, seeds=range(8)):  # type: ignore[no-untyped-def]
    """(approx, reference) I_sem of 3 random H = 4 paths per seed under `unknown`."""
    shape, n_cells = (side, side), side * side
    prior = make_count_prior(spec, n_cells)
    approx_all, ref_all = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        p, rho0, known = _occupancy(rng, prior, shape)
        sem, q = _belief(obs_model, rng, prior.n_max, len(known), shape, cells=known)
        p_open = p.copy()
        for c in sem.candidate_ids:
            p_open[c] = 0.0
        sem.undiscovered = undiscovered_mass(prior, p_open, len(known), rho0, n_cells)
        state = SemanticState.from_belief(sem, q)
        gain = SemanticGainModel.create(
            obs_model, state.attributes, state.targets, 4, np.random.default_rng(100 + seed)
        )
        paths = enumerate_paths((int(rng.integers(side)), int(rng.integers(side))), 4, shape)
        for i in rng.choice(len(paths), 3, replace=False):
            approx_all.append(semantic_eig_path(gain, state, p, paths[i], 1, 0.9))
            r, _ = semantic_eig_reference(
                obs_model, state, p, paths[i], 1, 0.9, 12000, rng, count=(prior, rho0)
            )
            ref_all.append(r)
    return np.array(approx_all), np.array(ref_all)


@pytest.mark.parametrize("spec,side,seeds", [("poisson:6", 6, 8), ("poisson:8", 10, 6)])
def test_unknown_count_decomposition_within_budget(obs_model, spec, side, seeds) -> None:  # type: ignore[no-untyped-def]
    """The brute-force check of test_semantic_eig under `unknown` (H = 4, 0..2 known), on
    occupancy maps grown from the count prior's ρ₀ by looks at a world drawn from it.

    Measured: mean relative gap 7.2 % (poisson:6, 6×6) and 3.8 % (poisson:8, 10×10), the
    issue's budget is a mean <= 10 %. A flat prior is worse (next test).
    """
    a, r = _gaps(obs_model, spec, side, range(seeds))
    rel = np.abs(a - r) / np.abs(r)
    corr = float(np.corrcoef(a, r)[0, 1])
    print(
        f"\nunknown-count ({spec}, {side}x{side}): mean rel gap {rel.mean():.1%}, "
        f"max {rel.max():.1%}, corr {corr:.3f} over {len(r)} paths"
    )
    assert rel.mean() <= 0.10
    assert corr > 0.95


def test_flat_prior_decomposition_is_conservative(obs_model) -> None:  # type: ignore[no-untyped-def]
    """uniform:1,20 on 10×10: several discoveries on one path tell jointly more about the
    count than the sum of their single effects, so the decomposition underestimates I_sem
    (measured on this set: mean relative gap 159 %, corr ≈ 0.98); it stays ordered like the
    reference and below it."""
    a, r = _gaps(obs_model, "uniform:1,20", 10, range(4))
    rel = np.abs(a - r) / np.abs(r)
    print(f"\nunknown-count (uniform:1,20, 10x10): mean rel gap {rel.mean():.1%}")
    assert float(np.corrcoef(a, r)[0, 1]) > 0.9
    assert np.mean(a <= r + 0.02) >= 0.9
