"""Stopping rules: the threshold rule, the registry, and Learn-then-Test's risk bound."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.planning.stopping import (
    STOPPING_RULES,
    RiskStop,
    ThresholdStop,
    binomial_tail_pvalue,
    episode_outcomes,
    make_stop_rule,
    min_episodes_to_certify,
    select_threshold,
)


def test_registry_and_specs() -> None:
    assert {"threshold", "risk"} <= set(STOPPING_RULES)
    assert make_stop_rule(None, 0.95).get_params() == {"eta": 0.95}
    assert make_stop_rule("threshold:0.9", 0.95).eta == 0.9
    assert make_stop_rule("risk:eps=0.05:lam=0.99", 0.95).lam == 0.99
    assert ThresholdStop(0.95).should_stop(0.95) and not ThresholdStop(0.95).should_stop(0.94)
    for bad in ("threshold:1.5", "threshold:nan", "risk:0", "risk:0.05", "risk:eps=2:lam=0.9",
                "nope:1", "threshold:eta=0.9:x=1"):  # fmt: skip
        with pytest.raises(ConfigError):
            make_stop_rule(bad, 0.95)
    with pytest.raises(ConfigError, match="calibrate-stop"):
        RiskStop(0.05)


def test_episode_outcomes_first_crossing() -> None:
    max_pi = [[0.2, 0.6, 0.97, 0.99], [0.5, 0.5, 0.5]]
    ok = [[False, False, True, True], [False, False, False]]
    n_stop, n_wrong, t = episode_outcomes(max_pi, ok, [0.98, 0.9, 0.55, 0.5])
    assert n_stop.tolist() == [1, 1, 1, 2]
    assert n_wrong.tolist() == [0, 0, 1, 2]  # at 0.55 the first episode stops at t=1, wrong
    assert t[0] == 3 and t[3] == (1 + 0) / 2


def test_min_episodes_and_pvalue() -> None:
    n = min_episodes_to_certify(0.05, 0.1)
    assert n == 45
    assert binomial_tail_pvalue(0, n, 0.05) <= 0.1 < binomial_tail_pvalue(0, n - 1, 0.05)


def _synthetic(n: int, rng: np.random.Generator) -> tuple[list[list[float]], list[list[bool]]]:
    """Episodes whose declaration at confidence λ is wrong with probability 0.3·(1 − λ)/0.5.

    The true conditional error at threshold λ is known in closed form, so the certified λ̂
    can be checked against it: err(λ) = E[wrong | stop at λ] = 0.6·(1 − λ) for every
    episode reaching λ (all of them, since every trajectory rises to 0.9999).
    """
    pis, oks = [], []
    for _ in range(n):
        t = np.linspace(0.3, 0.9999, 40)
        u = rng.random()
        # wrong whenever u < 0.6 (1 - pi): the declaration at pi is wrong with that chance
        pis.append(t.tolist())
        oks.append((u >= 0.6 * (1.0 - t)).tolist())
    return pis, oks


def test_certified_threshold_controls_the_true_error() -> None:
    eps, delta = 0.05, 0.1
    failures = 0
    reps = 60
    for r in range(reps):
        rng = np.random.default_rng(r)
        pis, oks = _synthetic(300, rng)
        sel = select_threshold(pis, oks, eps, delta)
        assert sel.lam is not None
        true_err = 0.6 * (1.0 - sel.lam)
        failures += true_err > eps
    # the guarantee: P(true error > eps) <= delta over calibration draws (with slack for 60 reps)
    assert failures / reps <= delta + 0.08
    # and it is not vacuous: λ̂ is near the oracle 1 - eps/0.6 ≈ 0.917
    rng = np.random.default_rng(99)
    sel = select_threshold(*_synthetic(2000, rng), eps, delta)
    assert sel.lam is not None and 0.88 < sel.lam < 0.96


def test_too_few_episodes_certify_nothing() -> None:
    rng = np.random.default_rng(0)
    pis, oks = _synthetic(20, rng)
    sel = select_threshold(pis, oks, 0.05, 0.1)
    assert sel.lam is None and max(sel.n_stop) == 20 < min_episodes_to_certify(0.05, 0.1)
