"""Semantic EIG (eq. 14, 17): the per-candidate approximation, its batch form, and brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, compatibility_from_log_evidence
from vlmsearch.belief.identity import entropy_from_odds, odds_from_log_evidence
from vlmsearch.belief.semantic import identity_posterior, semantic_entropy
from vlmsearch.planning import (
    EIGPlanner,
    SemanticState,
    enumerate_paths,
    semantic_eig_path,
    semantic_eig_reference,
)
from vlmsearch.planning.gain_sampling import binomial_thinning
from vlmsearch.planning.paths import move_sequences
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.world import PAPER_VOCABULARY, parse_description

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)


def random_belief(model, rng, n_total, n_known, shape=(6, 6)):  # type: ignore[no-untyped-def]
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight)
    cells: set[tuple[int, int]] = set()
    while len(cells) < n_known:
        cells.add((int(rng.integers(shape[0])), int(rng.integers(shape[1]))))
    queried = {}
    for c in sorted(cells):
        for _ in range(int(rng.integers(1, 4))):
            dist = {f.name: rng.dirichlet(np.ones(f.k) * 1.5) for f in PAPER_VOCABULARY}
            sem.update(c, dist, float(rng.uniform(0, 1)))
        queried[c] = frozenset({c})
    return sem, queried


def test_odds_and_entropy_match_belief_functions(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    for n_known in (0, 1, 4, 6):
        sem, q = random_belief(obs_model, rng, 6, n_known)
        state = SemanticState.from_belief(sem, q)
        if n_known:
            mu = compatibility_from_log_evidence(state.log_evidence, state.targets).ravel()
            np.testing.assert_allclose(
                odds_from_log_evidence(state.log_evidence, state.targets), mu / (1 - mu)
            )
        o = state.odds()
        z = o.sum() + (6 - n_known)
        y = (o * np.log(o)).sum()
        assert float(entropy_from_odds(z, y)) == pytest.approx(sem.entropy(), abs=1e-10)
        pi, pi0 = identity_posterior(sem.compatibilities(), 6)
        assert sem.entropy() == pytest.approx(semantic_entropy(pi, pi0, 6))


def test_binomial_thinning() -> None:
    g = np.array([0.0, 1.0, 1.5, 1.75])
    out = binomial_thinning(g, 0.9)
    assert out[0] == 0.0
    assert out[1] == pytest.approx(0.9)
    assert out[2] == pytest.approx(2 * 0.9 * 0.1 * 1.0 + 0.81 * 1.5)
    k = np.arange(4)
    expected = sum(math.comb(3, int(i)) * 0.9**i * 0.1 ** (3 - i) * g[i] for i in k)
    assert out[3] == pytest.approx(expected)


def test_gain_tables_shape_and_meaning(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    sem, q = random_belief(obs_model, rng, 10, 2)
    state = SemanticState.from_belief(sem, q)
    gain = SemanticGainModel.create(obs_model, state.attributes, state.targets, 5, rng, 2048)
    g_known, g_new = gain.gains_by_answers(state)
    assert g_known.shape == (2, 6) and g_new.shape == (6,)
    assert g_known[:, 0].tolist() == [0.0, 0.0] and g_new[0] == 0.0
    # discovery is valued through the undiscovered hypothesis, more looks are worth more,
    assert 0 < g_new[1] < g_new[2] < g_new[5]
    # ... with diminishing returns
    assert np.all(np.diff(g_new[1:]) < g_new[1])
    # no undiscovered candidates left: discovery is worth nothing
    full, qf = random_belief(obs_model, rng, 3, 3)
    _, g_new_full = gain.gains_by_answers(SemanticState.from_belief(full, qf))
    assert np.all(g_new_full == 0)


def test_resolved_candidate_has_little_value(obs_model) -> None:  # type: ignore[no-untyped-def]
    """A candidate whose attributes are certain gains (almost) nothing from more looks."""
    sem = SemanticBelief(PAPER_VOCABULARY, DESC, 10, obs_model.weight)
    sure_wrong = {"color": [0.0, 1.0, 0.0], "shape": [1.0, 0.0, 0.0], "pattern": [0, 1.0, 0]}
    unsure = {f.name: np.full(3, 1 / 3) for f in PAPER_VOCABULARY}
    for _ in range(6):
        sem.update((1, 1), sure_wrong, 0.9)
    sem.update((3, 3), unsure, 0.9)
    state = SemanticState.from_belief(sem, {})
    gain = SemanticGainModel.create(
        obs_model, state.attributes, state.targets, 5, np.random.default_rng(0), 2048
    )
    g_known, _ = gain.gains_by_answers(state)
    assert abs(g_known[0, 5]) < 1e-3
    assert g_known[1, 1] > 0.01


@pytest.mark.parametrize("requery", [False, True])
def test_batch_scores_equal_per_path(obs_model, make_view, requery) -> None:  # type: ignore[no-untyped-def]
    view = make_view(obs_model, 7, n_known=4, requery=requery)
    planner = EIGPlanner(alpha=0.0, beta=1.0)
    scores = planner.score_paths(view, np.random.default_rng(0))
    gain = planner._gain
    assert gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    offsets, _ = move_sequences(5)
    feasible = np.nonzero(scores.feasible)[0]
    picks = np.random.default_rng(2).choice(feasible, 60, replace=False)
    for i in picks:
        path = offsets[i].astype(int) + np.array(view.position)
        expected = semantic_eig_path(
            gain, state, view.spatial.p, path, 1, view.sensor.p_detect, requery
        )
        assert scores.score[i] == pytest.approx(expected, abs=1e-10)
        assert scores.components(int(i))[1] == pytest.approx(expected, abs=1e-10)


def test_queried_from_cells_give_no_known_gain(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    """Under the no-re-query policy, a path only through used viewpoints gains nothing."""
    view = make_view(obs_model, 8, n_known=1)
    (cell,) = view.semantic.candidate_ids
    ring = frozenset((cell[0] + dx, cell[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))
    state = SemanticState.from_belief(view.semantic, {cell: ring})
    gain = SemanticGainModel.create(
        obs_model, state.attributes, state.targets, 5, np.random.default_rng(0), 512
    )
    zero_p = np.zeros(view.shape)
    path = [(cell[0] + 1, cell[1]), (cell[0], cell[1] + 1), (cell[0] - 1, cell[1])]
    assert semantic_eig_path(gain, state, zero_p, path, 1, 0.9) == 0.0
    free = SemanticState.from_belief(view.semantic, {})
    assert semantic_eig_path(gain, free, zero_p, path, 1, 0.9) > 0.0


def test_approximation_close_to_brute_force(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Per-candidate decomposition vs joint Monte Carlo over all outcomes of a path.

    Small cases (6×6 grid, N = 3..7, 0..2 known candidates, dense occupancy so paths see
    several possible discoveries, H = 4). Measured on this set: mean relative gap ≈ 8 %,
    max ≈ 19 %, correlation ≈ 0.97; the bounds below leave room for sampling noise.
    """
    rel, approx_all, ref_all = [], [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        n_total = int(rng.integers(3, 8))
        sem, q = random_belief(obs_model, rng, n_total, int(rng.integers(0, 3)))
        p = rng.beta(0.6, 4, size=(6, 6))
        state = SemanticState.from_belief(sem, q)
        gain = SemanticGainModel.create(
            obs_model, state.attributes, state.targets, 4, np.random.default_rng(100 + seed)
        )
        paths = enumerate_paths((int(rng.integers(6)), int(rng.integers(6))), 4, (6, 6))
        for i in rng.choice(len(paths), 3, replace=False):
            a = semantic_eig_path(gain, state, p, paths[i], 1, 0.9)
            r, _ = semantic_eig_reference(obs_model, state, p, paths[i], 1, 0.9, 12000, rng)
            approx_all.append(a)
            ref_all.append(r)
            rel.append(abs(a - r) / r)
    rel_arr = np.array(rel)
    corr = float(np.corrcoef(approx_all, ref_all)[0, 1])
    print(
        f"\nsemantic EIG approx vs brute force: mean rel gap {rel_arr.mean():.1%}, "
        f"max {rel_arr.max():.1%}, corr {corr:.3f} over {len(rel)} paths"
    )
    assert rel_arr.mean() < 0.12
    assert rel_arr.max() < 0.30
    assert corr > 0.9


def test_single_candidate_cases_are_nearly_exact(obs_model) -> None:  # type: ignore[no-untyped-def]
    """One possible discovery, or one known candidate, on a path: no interactions to ignore."""
    rng = np.random.default_rng(3)
    sem, _ = random_belief(obs_model, rng, 8, 1, shape=(8, 8))
    state = SemanticState.from_belief(sem, {})
    (cell,) = state.cells
    gain = SemanticGainModel.create(
        obs_model, state.attributes, state.targets, 5, np.random.default_rng(0), 4096
    )
    zero = np.zeros((8, 8))
    ring = [(cell[0] + dx, cell[1] + dy) for dx, dy in ((1, 0), (1, 1), (0, 1), (-1, 1))]
    ring = [(min(max(x, 0), 7), min(max(y, 0), 7)) for x, y in ring]
    a = semantic_eig_path(gain, state, zero, ring, 1, 0.9)
    r, se = semantic_eig_reference(obs_model, state, zero, ring, 1, 0.9, 30000, rng)
    assert abs(a - r) < 4 * se + 0.03 * r
    one = np.zeros((8, 8))
    far = (7 - cell[0] // 4 * 7, 7 - cell[1] // 4 * 7)  # a corner away from the candidate
    one[far] = 0.4
    near = [
        (min(max(far[0] + dx, 0), 7), min(max(far[1] + dy, 0), 7)) for dx, dy in ((0, 1), (1, 1))
    ]
    a = semantic_eig_path(gain, state, one, near, 1, 0.9)
    r, se = semantic_eig_reference(obs_model, state, one, near, 1, 0.9, 30000, rng)
    assert abs(a - r) < 4 * se + 0.03 * r
