"""Any number of attribute families with any number of values (issue 31, item 1).

The maths (eq. 7-12 fusion and posterior, eq. 14/17 semantic EIG, calibration per family
x quality bin, the hard-distractor rule) is checked against straightforward references on
random vocabularies of 1 to `MAX_FAMILIES` families with 2 to 8 values each; the paper's
three-family vocabulary is pinned elsewhere (`tests/study/test_paper_trials_unchanged.py`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief
from vlmsearch.belief.calibration import AttributeAnswers, fit_calibration
from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.config import WorldConfig
from vlmsearch.errors import DescriptionError
from vlmsearch.planning import (
    SemanticState,
    enumerate_paths,
    semantic_eig_path,
    semantic_eig_reference,
)
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.world.attributes import Description
from vlmsearch.world.scenario import generate_scenario, is_hard_distractor
from vlmsearch.world.vocabulary import MAX_FAMILIES, MAX_VALUES, AttributeFamily, Vocabulary


def random_vocabulary(rng: np.random.Generator, n_families: int, k_max: int = 8) -> Vocabulary:
    fams = tuple(
        AttributeFamily(
            f"fam{i}", tuple(f"v{i}x{j}" for j in range(int(rng.integers(2, k_max + 1))))
        )
        for i in range(n_families)
    )
    return Vocabulary(f"random{n_families}", fams)


def random_description(rng: np.random.Generator, vocab: Vocabulary) -> Description:
    n_desc = int(rng.integers(1, len(vocab.families) + 1))
    chosen = rng.choice(len(vocab.families), size=n_desc, replace=False)
    mapping = {}
    for i in sorted(int(c) for c in chosen):
        fam = vocab.families[i]
        mapping[fam.name] = fam.values[int(rng.integers(fam.k))]
    return Description.from_mapping(mapping, vocab)


def ref_softmax_of_fused(obs: Sequence[tuple[Sequence[float], float]], k: int) -> list[float]:
    lam = [0.0] * k
    for q, w in obs:
        for v in range(k):
            lam[v] += w * math.log(max(q[v], 1e-4))
    m = max(lam)
    e = [math.exp(x - m) for x in lam]
    return [x / sum(e) for x in e]


@pytest.mark.parametrize("n_families", [1, 2, 4, 5, MAX_FAMILIES])
def test_belief_matches_reference_for_any_families(n_families: int) -> None:
    """Eq. 7-11 on a random vocabulary: fused distributions, mu and pi as a plain reference."""
    rng = np.random.default_rng(n_families)
    vocab = random_vocabulary(rng, n_families)
    desc = random_description(rng, vocab)
    n = 7
    weights = {f.name: float(rng.uniform(0.2, 1.0)) for f in vocab}
    belief = SemanticBelief(vocab, desc, n, reliability=lambda a, q: weights[a] * q)
    obs: dict[int, dict[str, list[tuple[list[float], float]]]] = {}
    for _ in range(30):
        cid = int(rng.integers(0, n))
        quality = float(rng.uniform(0.2, 1.0))
        dists = {}
        for fam in vocab:
            q = rng.dirichlet(np.ones(fam.k))
            dists[fam.name] = q
            obs.setdefault(cid, {}).setdefault(fam.name, []).append(
                (q.tolist(), weights[fam.name] * quality)
            )
        belief.update(cid, dists, quality)
    ids, pi, pi0 = belief.posterior()
    targets = dict(zip(desc.described, desc.targets(vocab), strict=True))
    mus = []
    for cid in ids:
        mu = 1.0
        for fam in vocab:
            p = ref_softmax_of_fused(obs[cid][fam.name], fam.k)
            np.testing.assert_allclose(belief.fused(cid)[fam.name], p, atol=1e-12)
            if fam.name in targets:
                t = targets[fam.name]
                assert isinstance(t, int)
                mu *= p[t]
        mus.append(min(max(mu, 1e-6), 1 - 1e-6))
    np.testing.assert_allclose(belief.compatibilities(), mus, atol=1e-12)
    odds = [m / (1 - m) for m in mus]
    den = sum(odds) + (n - len(mus))
    np.testing.assert_allclose(pi, [o / den for o in odds], atol=1e-9)
    assert pi0 == pytest.approx((n - len(mus)) / den, abs=1e-9)


@pytest.mark.parametrize(
    ("n_families", "bound"), [(1, 0.2), (4, 0.2), (5, 0.2), (MAX_FAMILIES, 0.4)]
)
def test_semantic_eig_close_to_brute_force_for_any_families(n_families: int, bound: float) -> None:
    """Eq. 14/17's per-candidate approximation against the joint Monte Carlo reference.

    6x6 grid, N = 3..6, 0..2 known candidates, an occupancy map holding the N - known
    undiscovered ones, H = 4. Mean absolute gap over the mean reference, measured under
    this setup: the paper vocabulary 9-18 %; random vocabularies of 3-5 families with 2-8
    values 5-18 %; 8 described families 20-31 %, the approximation over-counting the gain
    (bias +8 to +20 %): the gap grows with the number of described families.
    """
    rng = np.random.default_rng(10 + n_families)
    vocab = random_vocabulary(rng, n_families)
    desc = random_description(rng, vocab)
    model = default_observation_model(vocab, 0)
    approx, ref = [], []
    for seed in range(5):
        r = np.random.default_rng(100 * n_families + seed)
        n_total = int(r.integers(3, 7))
        sem = SemanticBelief(vocab, desc, n_total, model.weight)
        queried = {}
        for c in [(1, 1), (4, 2)][: int(r.integers(0, 3))]:
            dist = {f.name: r.dirichlet(np.ones(f.k) * 1.5) for f in vocab}
            sem.update(c, dist, float(r.uniform(0, 1)))
            queried[c] = frozenset({c})
        state = SemanticState.from_belief(sem, queried)
        gain = SemanticGainModel.create(model, state.attributes, state.targets, 4, r)
        p = r.beta(0.6, 4, size=(6, 6))
        p = np.clip(p * (n_total - len(queried)) / p.sum(), 0.0, 0.95)
        for c in queried:
            p[c] = 0.0
        paths = enumerate_paths((int(r.integers(6)), int(r.integers(6))), 4, (6, 6))
        for i in r.choice(len(paths), 2, replace=False):
            a = semantic_eig_path(gain, state, p, paths[i], 1, 0.9)
            b, _ = semantic_eig_reference(model, state, p, paths[i], 1, 0.9, 6000, r)
            assert 0.0 <= a <= sem.entropy() + 1e-9  # never more than there is to learn
            approx.append(a)
            ref.append(b)
    gap = np.abs(np.array(approx) - np.array(ref)).mean() / np.mean(ref)
    assert gap < bound


@pytest.mark.parametrize("n_families", [2, 5])
def test_gain_tables_have_one_axis_per_family(n_families: int) -> None:
    rng = np.random.default_rng(n_families)
    vocab = random_vocabulary(rng, n_families)
    desc = random_description(rng, vocab)
    model = default_observation_model(vocab, 0)
    assert model.attribute_names == vocab.attribute_names
    for fam in vocab:
        assert model[fam.name].answers.shape[1] == fam.k
    sem = SemanticBelief(vocab, desc, 5, model.weight)
    state = SemanticState.from_belief(sem, {})
    assert len(state.attributes) == len(desc.described)


def test_calibration_fits_every_family_and_bin() -> None:
    """A calibration of a 5-family vocabulary: one weight per family x quality bin."""
    rng = np.random.default_rng(5)
    vocab = random_vocabulary(rng, 5, k_max=4)
    n = 600
    quality = rng.uniform(0, 1, n)
    targets = tuple(f"t{i % 60}" for i in range(n))
    answers = {}
    for f in vocab:
        labels = rng.integers(0, f.k, n)
        # always confident (0.9), right with probability 0.35-0.95 growing with quality:
        # the blurry answers are overconfident and earn a smaller weight
        right = rng.random(n) < 0.35 + 0.6 * quality
        said = np.where(right, labels, (labels + rng.integers(1, f.k, n)) % f.k)
        q = np.full((n, f.k), 0.1 / (f.k - 1))
        q[np.arange(n), said] = 0.9
        answers[f.name] = AttributeAnswers(f.name, f.values, q, labels, quality, targets)
    cal = fit_calibration(answers, vocab, interface="direct-score", n_bins=4, seed=0)
    for f in vocab:
        w = cal.observation_model[f.name].weights
        assert w.shape == (4,)
        assert w[-1] > w[0]  # sharper images earn a larger weight in every family


def test_hard_distractors_with_five_families() -> None:
    """Hard distractors share >= 1 described family with the target and differ on >= 1."""
    from vlmsearch.world.attributes import get_vocabulary

    cfg = WorldConfig(vocabulary="paper5", n_candidates=10, hard_fraction=0.6)
    for seed in range(20):
        sc = generate_scenario(cfg, np.random.default_rng(seed))
        assert len(sc.vocabulary.families) == 5
        assert len(sc.description.described) == 5
        target = sc.target.attribute_dict()
        hard = [
            c
            for c in sc.candidates
            if c.id != sc.target_id
            and is_hard_distractor(c.attribute_dict(), target, sc.description)
        ]
        assert len(hard) >= round(0.6 * 9)
        assert all(
            not sc.description.matches(c.attribute_dict())
            for c in sc.candidates
            if c.id != sc.target_id
        )
    assert get_vocabulary("paper5").attribute_names == (
        "color",
        "shape",
        "pattern",
        "size",
        "outline",
    )


def test_limits_on_families_and_values() -> None:
    with pytest.raises(DescriptionError, match=f"at most {MAX_FAMILIES}"):
        random_vocabulary(np.random.default_rng(0), MAX_FAMILIES + 1)
    with pytest.raises(DescriptionError, match=f"at most {MAX_VALUES}"):
        AttributeFamily("big", tuple(f"w{i}" for i in range(MAX_VALUES + 1)))
    with pytest.raises(DescriptionError, match="at least two values"):
        AttributeFamily("one", ("only",))
    with pytest.raises(DescriptionError, match="two attribute families"):
        Vocabulary("clash", (AttributeFamily("a", ("x", "y")), AttributeFamily("b", ("y", "z"))))
    with pytest.raises(DescriptionError, match="no attribute family"):
        Vocabulary("empty", ())


def test_unranked_nonmatching_combinations_equal_the_listed_ones() -> None:
    """`unrank_nonmatching` gives exactly the listed array's rows, for crisp and weighted."""
    import itertools

    from vlmsearch.planning.semantic_gain import unrank_nonmatching
    from vlmsearch.planning.semantic_state import acceptable_values, target_weights

    rng = np.random.default_rng(7)
    for _ in range(40):
        ks = [int(k) for k in rng.integers(2, 6, size=int(rng.integers(1, 5)))]
        targets = tuple(
            int(rng.integers(k)) if rng.random() < 0.5 else tuple(rng.choice([0.0, 0.5, 1.0], k))
            for k in ks
        )
        combos = np.array(list(itertools.product(*(range(k) for k in ks))), dtype=np.int64)
        others = combos[target_weights(combos, targets) <= 0.0]
        got = unrank_nonmatching(np.arange(len(others)), acceptable_values(ks, targets))
        np.testing.assert_array_equal(got, others)


def test_gain_model_of_a_large_vocabulary_needs_no_listing() -> None:
    """8 families x 8 values (16.7 M combinations): built without listing them."""
    vocab = Vocabulary(
        "big",
        tuple(AttributeFamily(f"f{i}", tuple(f"v{i}x{j}" for j in range(8))) for i in range(8)),
    )
    desc = Description.from_mapping({f.name: f.values[0] for f in vocab}, vocab)
    model = default_observation_model(vocab, 0)
    sem = SemanticBelief(vocab, desc, 5, model.weight)
    state = SemanticState.from_belief(sem, {})
    gain = SemanticGainModel.create(
        model, state.attributes, state.targets, 4, np.random.default_rng(0)
    )
    assert gain._combos is None
    g_known, g_new = gain.gains_by_answers(state)
    assert g_known.shape[0] == 0 and np.all(np.isfinite(g_new)) and g_new[-1] > g_new[0]
