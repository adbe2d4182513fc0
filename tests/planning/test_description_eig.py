"""The planner's semantic EIG over a weighted description: one-hot weights give the crisp
gains, and the approximation stays close to joint brute force for or/not/hedged targets."""

from __future__ import annotations

import numpy as np

from vlmsearch.belief import SemanticBelief
from vlmsearch.planning import (
    SemanticState,
    enumerate_paths,
    semantic_eig_path,
    semantic_eig_reference,
)
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.world import PAPER_VOCABULARY, parse_description

V = PAPER_VOCABULARY


def _belief(desc, model, rng, n_total, n_known):  # type: ignore[no-untyped-def]
    sem = SemanticBelief(V, desc, n_total, model.weight)
    cells: set[tuple[int, int]] = set()
    while len(cells) < n_known:
        cells.add((int(rng.integers(6)), int(rng.integers(6))))
    for c in sorted(cells):
        for _ in range(int(rng.integers(1, 4))):
            sem.update(c, {f.name: rng.dirichlet(np.ones(f.k) * 1.5) for f in V}, rng.uniform())
    return sem


def test_one_hot_weights_give_the_crisp_gains(obs_model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    sem = _belief(parse_description("red striped triangle", V), obs_model, rng, 6, 3)
    state = SemanticState.from_belief(sem, {})
    one_hot = tuple(tuple(float(i == t) for i in range(3)) for t in state.targets)
    crisp = SemanticGainModel.create(
        obs_model, state.attributes, state.targets, 4, np.random.default_rng(5)
    )
    soft = SemanticGainModel.create(
        obs_model, state.attributes, one_hot, 4, np.random.default_rng(5)
    )
    soft_state = SemanticState(state.cells, state.log_evidence, state.attributes, one_hot, 6)
    for a, b in zip(crisp.gains_by_answers(state), soft.gains_by_answers(soft_state), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def _gaps(desc, model) -> tuple[list[float], list[float]]:  # type: ignore[no-untyped-def]
    approx, ref = [], []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        sem = _belief(desc, model, rng, int(rng.integers(3, 7)), int(rng.integers(0, 3)))
        state = SemanticState.from_belief(sem, {})
        p = rng.beta(0.6, 4, size=(6, 6))
        gain = SemanticGainModel.create(
            model, state.attributes, state.targets, 4, np.random.default_rng(seed)
        )
        paths = enumerate_paths((int(rng.integers(6)), int(rng.integers(6))), 4, (6, 6))
        for i in rng.choice(len(paths), 2, replace=False):
            approx.append(semantic_eig_path(gain, state, p, paths[i], 1, 0.9))
            ref.append(semantic_eig_reference(model, state, p, paths[i], 1, 0.9, 12000, rng)[0])
    return approx, ref


def test_weighted_approximation_as_close_to_brute_force_as_crisp(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Small cases (6x6, H = 4): the per-candidate approximation's gap to the joint Monte
    Carlo for or/not/hedged descriptions is about that of the crisp one on the same cases."""
    a, r = _gaps(parse_description("red striped triangle", V), obs_model)
    crisp_gap = float(np.mean(np.abs(np.subtract(a, r)) / r))
    crisp_corr = float(np.corrcoef(a, r)[0, 1])
    for text in ["red or green triangle", "not striped, square", "reddish circle"]:
        a, r = _gaps(parse_description(text, V), obs_model)
        gap = float(np.mean(np.abs(np.subtract(a, r)) / r))
        corr = float(np.corrcoef(a, r)[0, 1])
        print(
            f"\n{text!r}: mean rel gap {gap:.1%}, corr {corr:.3f} "
            f"(crisp {crisp_gap:.1%}, {crisp_corr:.3f})"
        )
        assert gap < crisp_gap + 0.05
        assert corr > crisp_corr - 0.05
