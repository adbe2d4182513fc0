"""Query policies: the registry and specs, the agent's choice, and the planner counting the
looks each policy spends (batch path scores equal a direct per-path count, every policy)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from vlmsearch.config import BlurConfig, SensorConfig
from vlmsearch.errors import ConfigError
from vlmsearch.planning import EIGPlanner, SemanticState, spatial_eig_exact
from vlmsearch.planning.paths import move_sequences
from vlmsearch.planning.query_policy import (
    QUERY_POLICIES,
    Budget,
    CostAware,
    EveryView,
    Selective,
    budget_losses,
    first_look,
    make_query_policy,
    query_policy_names,
    truncate_gains,
)

Cell = tuple[int, int]
POLICIES = [
    "every",
    "selective:tau=0.01",
    "selective:tau=0.05",
    "selective:tau=0.03:discover=true",
    "budget:k=1",
    "budget:k=2",
]


# -- registry and specs ---------------------------------------------------------------------


def test_registry_and_specs() -> None:
    assert {"every", "selective", "budget", "cost"} <= set(query_policy_names())
    assert QUERY_POLICIES.group == "vlmsearch.query_policies"
    assert isinstance(make_query_policy(None), EveryView)
    assert isinstance(make_query_policy(""), EveryView)
    sel = make_query_policy("selective:tau=0.03")
    assert isinstance(sel, Selective) and sel.tau == 0.03 and sel.keeps_skipped
    assert make_query_policy("selective:0.1") == Selective(0.1)  # positional
    assert make_query_policy("SELECTIVE:tau=1").tau == 1.0  # int converted to float
    b = make_query_policy("budget:k=2")
    assert isinstance(b, Budget) and b.per_step == 2 and not b.keeps_skipped
    assert make_query_policy("budget:k=2.0").k == 2
    assert make_query_policy("cost:bits_per_1k_tokens=0.5") == CostAware(0.5)
    for spec in ("every", "selective:tau=0.03", "budget:k=1", "cost:bits_per_1k_tokens=0.5"):
        policy = make_query_policy(spec)
        assert make_query_policy(policy.spec) == policy  # canonical specs parse back
    assert EveryView().per_step is None and Selective().per_step is None


@pytest.mark.parametrize(
    "spec",
    [
        "selective:tau=-0.1",
        "selective:tau=nan",
        "selective:tau=inf",
        "selective:tau=abc",
        "selective:x=1",
        "selective:tau=0.1:discover=2",
        "selective:0.1:0.2",
        "budget:k=0",
        "budget:k=-1",
        "budget:k=1.5",
        "budget:k=true",
        "cost:bits_per_1k_tokens=-1",
        "every:tau=1",
        "nope",
        ":tau=1",
    ],
)
def test_bad_specs_raise_config_error(spec: str) -> None:
    with pytest.raises(ConfigError):
        make_query_policy(spec)


def test_bad_direct_values() -> None:
    for bad in (float("nan"), -1.0, True, "0.1"):
        with pytest.raises(ConfigError):
            Selective(bad)  # type: ignore[arg-type]
    for bad in (0, 1.5, True):
        with pytest.raises(ConfigError):
            Budget(bad)  # type: ignore[arg-type]


# -- the agent's choice ---------------------------------------------------------------------


def test_select() -> None:
    g = np.array([0.2, -0.001, 0.05, 0.2, 0.0])
    assert EveryView().select(g).all() and not EveryView().wants_gains(5)
    assert Selective(0.0).select(g).all() and not Selective(0.0).wants_gains(5)
    assert Selective(0.05).select(g).tolist() == [True, False, True, True, False]
    assert Selective(0.05).wants_gains(1) and not Selective(0.05).wants_gains(0)
    assert Budget(1).select(g).tolist() == [True, False, False, False, False]  # tie: first
    assert Budget(2).select(g).tolist() == [True, False, False, True, False]
    assert Budget(9).select(g).all()
    assert not Budget(2).wants_gains(2) and Budget(2).wants_gains(3)


def test_cost_policy_resolves_to_a_threshold_from_the_tokens() -> None:
    cost = CostAware(bits_per_1k_tokens=0.1)
    assert isinstance(cost.resolved(None), EveryView)  # nothing known before a query
    assert cost.resolved(500.0) == Selective(0.05)


# -- the planner's side -----------------------------------------------------------------------


def test_truncate_1d() -> None:
    g = np.array([[0.0, 0.5, 0.6, 0.61, 0.9], [0.0, 0.01, 0.3, 0.4, 0.5]])
    np.testing.assert_array_equal(
        truncate_gains(g, 0.05), [[0.0, 0.5, 0.6, 0.6, 0.6], [0.0, 0.0, 0.0, 0.0, 0.0]]
    )
    assert Selective(0.0).truncate(g, False) is g and EveryView().truncate(g, False) is g
    np.testing.assert_array_equal(truncate_gains(g, 1e9), np.zeros_like(g))
    np.testing.assert_array_equal(truncate_gains(g, -1.0), g)


def _truncate_2d_reference(g: np.ndarray, tau: float, first_free: bool) -> np.ndarray:
    """Far answers first while the far marginal >= τ, then near ones (docstring); with
    `first_free` the very first answer is taken whatever it is worth."""
    k1 = g.shape[0]
    out = np.empty_like(g)
    for kn, kf in itertools.product(range(k1), range(k1)):
        af = 0
        while af < kf and (g[0, af + 1] - g[0, af] >= tau or (first_free and af == 0)):
            af += 1
        an = 0
        while an < kn and (
            g[an + 1, af] - g[an, af] >= tau or (first_free and an == 0 and af == 0)
        ):
            an += 1
        out[kn, kf] = g[an, af]
    return out


@pytest.mark.parametrize("first_free", [False, True])
def test_truncate_2d_against_a_loop(first_free: bool) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        g = np.cumsum(np.cumsum(rng.normal(0.03, 0.05, (4, 5, 5)), axis=1), axis=2)
        g[:, 0, 0] = 0.0
        tau = float(rng.uniform(0.0, 0.1))
        got = truncate_gains(g, tau, by_distance=True, first_free=first_free)
        for j in range(g.shape[0]):
            np.testing.assert_array_equal(got[j], _truncate_2d_reference(g[j], tau, first_free))


def test_discover_takes_the_first_answer_of_a_new_candidate() -> None:
    g = np.array([0.0, -0.05, 0.02, 0.08, 0.1])  # a first answer that raises eq. 12
    plain, disc = Selective(0.01), Selective(0.01, discover=True)
    np.testing.assert_array_equal(plain.truncate(g, False, discovery=True), np.zeros(5))
    np.testing.assert_array_equal(
        disc.truncate(g, False, discovery=True), [0, -0.05, 0.02, 0.08, 0.1]
    )
    np.testing.assert_array_equal(disc.truncate(g, False), np.zeros(5))  # known: thresholded
    gains, new = np.array([-0.05, 0.005, 0.2]), np.array([True, False, False])
    assert plain.select(gains, new).tolist() == [False, False, True]
    assert disc.select(gains, new).tolist() == [True, False, True]
    assert make_query_policy("selective:tau=0.01:discover=true") == disc
    assert disc.spec == "selective:tau=0.01:discover=true" and plain.spec == "selective:tau=0.01"


def test_budget_losses_against_enumeration() -> None:
    rng = np.random.default_rng(0)
    for k in (1, 2, 3):
        v = rng.uniform(0, 1, (5, 7))
        v[1, 0] = v[3, 0]  # a tie
        q = rng.uniform(0, 1, (5, 7))
        want = np.zeros(7)
        for present in itertools.product([0, 1], repeat=5):
            mask = np.array(present, dtype=bool)[:, None]
            prob = np.prod(np.where(mask, q, 1 - q), axis=0)
            for col in range(7):
                vals = sorted(v[mask[:, 0], col], reverse=True)
                want[col] += prob[col] * sum(vals[k:])
        np.testing.assert_allclose(budget_losses(v, q, k), want, atol=1e-12)


# -- batch path scores = a direct count along each path, for every policy -------------------------


def _chebyshev(a: Cell, b: Cell) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def _looks(path: list[Cell], cell: Cell, reach: int, used: frozenset[Cell], requery: bool):  # type: ignore[no-untyped-def]
    """(near, far) opportunities for `cell` along `path` under the camera's rule."""
    near = far = 0
    seen: set[Cell] = set()
    for pos in path:
        d = _chebyshev(pos, cell)
        if d <= reach and (requery or (pos not in seen and pos not in used)):
            near, far = (near + 1, far) if d == 0 else (near, far + 1)
        seen.add(pos)
    return near, far


def _step_loss(view, gain, state, policy, pos, ri, p_d) -> float:  # type: ignore[no-untyped-def]
    """Expected value a per-step cap drops at `pos`, enumerated over which objects are there."""
    split = gain.distance is not None
    a_known, a_new = gain.gains_by_answers(state)
    a_known = policy.truncate(a_known, split)
    a_new = policy.truncate(a_new, split, discovery=True)
    known_first, new_first = first_look(a_known, split), first_look(a_new, split)
    index = {c: j for j, c in enumerate(state.cells)}
    w, h = view.shape
    values, presence = [], []
    for dx, dy in itertools.product(range(-ri, ri + 1), repeat=2):
        c = (pos[0] + dx, pos[1] + dy)
        if not (0 <= c[0] < w and 0 <= c[1] < h):
            continue
        kind = 0 if (dx, dy) == (0, 0) else 1
        if c in index:
            j = index[c]
            used = not view.requery_same_cell and pos in state.queried_from[j]
            values.append(known_first[j, kind])
            presence.append(0.0 if used else p_d)
        else:
            values.append(new_first[kind])
            presence.append(float(view.spatial.p[c]) * p_d)
    total = 0.0
    for present in itertools.product([0, 1], repeat=len(values)):
        prob = np.prod([q if x else 1 - q for x, q in zip(present, presence, strict=True)])
        vals = sorted((v for x, v in zip(present, values, strict=True) if x), reverse=True)
        total += prob * sum(vals[policy.per_step :])
    return float(total)


def _direct_semantic(view, gain, state, policy, path, ri, p_d) -> float:  # type: ignore[no-untyped-def]
    g_known, g_new = gain.tables(state, p_d, policy)
    split = gain.distance is not None
    total = 0.0
    for j, cell in enumerate(state.cells):
        n, f = _looks(path, cell, ri, state.queried_from[j], view.requery_same_cell)
        total += float(g_known[j, n, f] if split else g_known[j, n + f])
    known = set(state.cells)
    w, h = view.shape
    for x, y in itertools.product(range(w), range(h)):
        if (x, y) not in known:
            n, f = _looks(path, (x, y), ri, frozenset(), view.requery_same_cell)
            p = float(view.spatial.p[x, y])
            total += p * float(g_new[n, f] if split else g_new[n + f])
    if policy.per_step is not None:
        for t, pos in enumerate(path):
            if view.requery_same_cell or pos not in path[:t]:
                total -= _step_loss(view, gain, state, policy, pos, ri, p_d)
    return total


@pytest.mark.parametrize("spec", POLICIES)
@pytest.mark.parametrize("slope", [0.0, 0.6])
@pytest.mark.parametrize("requery", [False, True])
@pytest.mark.parametrize(("r", "ri"), [(1, 1), (2, 1)])
def test_batch_scores_equal_the_direct_count_for_every_policy(
    obs_model, make_view, spec, slope, requery, r, ri
) -> None:  # type: ignore[no-untyped-def]
    sensor = SensorConfig(radius=r, image_radius=ri)
    view = make_view(obs_model, 7, n_known=4, requery=requery, sensor=sensor, horizon=4)
    policy = make_query_policy(spec)
    view = dataclasses.replace(view, blur=BlurConfig(distance_slope=slope), query_policy=policy)
    planner = EIGPlanner(alpha=0.5, beta=0.5)
    scores = planner.score_paths(view, np.random.default_rng(0))
    gain = planner._gain
    assert gain is not None
    state = SemanticState.from_belief(view.semantic, view.queried_from)
    p_d, p_fa = sensor.p_detect, sensor.p_false_alarm
    offsets, _ = move_sequences(scores.horizon)
    feasible = np.nonzero(scores.feasible)[0]
    for i in np.random.default_rng(2).choice(feasible, 12, replace=False):
        path = [(int(x), int(y)) for x, y in offsets[i].astype(int) + np.array(view.position)]
        i_sp = spatial_eig_exact(view.spatial.p, path, r, p_d, p_fa)
        i_sem = _direct_semantic(view, gain, state, policy, path, ri, p_d)
        assert scores.score[i] == pytest.approx(0.5 * i_sp + 0.5 * i_sem, abs=1e-10)
        assert scores.components(int(i)) == pytest.approx((i_sp, i_sem), abs=1e-10)


@pytest.mark.parametrize("slope", [0.0, 0.6])
def test_every_and_zero_threshold_score_bit_for_bit(obs_model, make_view, slope) -> None:  # type: ignore[no-untyped-def]
    view = dataclasses.replace(make_view(obs_model, 5), blur=BlurConfig(distance_slope=slope))
    base = EIGPlanner().score_paths(view, np.random.default_rng(0)).score
    for policy in (EveryView(), Selective(0.0), CostAware(1.0)):  # cost unresolved: every
        got = EIGPlanner().score_paths(
            dataclasses.replace(view, query_policy=policy), np.random.default_rng(0)
        )
        np.testing.assert_array_equal(got.score, base)


def test_a_huge_threshold_leaves_no_semantic_gain(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    view = dataclasses.replace(make_view(obs_model, 5), query_policy=Selective(1e9))
    scores = EIGPlanner(alpha=0.0, beta=1.0).score_paths(view, np.random.default_rng(0))
    assert not scores.score[scores.feasible].any()


def test_selective_values_fewer_looks(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    """A threshold only removes looks: every path's I_sem shrinks (or stays) as τ grows."""
    view = make_view(obs_model, 9, n_known=4)
    prev = None
    for tau in (0.01, 0.03, 0.05, 0.2):  # (T = 0 is `every`: MC dips below 0 count there)
        v = dataclasses.replace(view, query_policy=Selective(tau))
        s = EIGPlanner(alpha=0.0, beta=1.0).score_paths(v, np.random.default_rng(0)).score
        if prev is not None:
            assert np.all(s <= prev + 1e-12)
        prev = s
