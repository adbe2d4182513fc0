"""Stopping rules (eq. 18) as a registry, and the risk-controlled threshold of Learn-then-Test.

A rule looks at the identity posterior and says whether to stop and declare its argmax
(eq. 19). Rules are named by spec in ``search.stop``:

- ``threshold:eta=ETA`` — the paper's rule: stop when max_j π(c_j) ≥ η (default: the
  preset's ``search.eta``, 0.95);
- ``risk:eps=EPS:lam=LAMBDA`` — stop when max π ≥ λ̂, where λ̂ was chosen on calibration
  episodes (`select_threshold`, `vlmsearch study calibrate-stop`) so that
  P(wrong declaration | stop) ≤ ε with probability ≥ 1 − δ over the calibration draw.

**What the risk rule guarantees** (Angelopoulos, Bates, Candès, Jordan, Lei, "Learn then
Test: Calibrating predictive algorithms to achieve risk control", 2021/2025): for each λ
of a decreasing grid, H0(λ): "the conditional error rate among stopped episodes exceeds
ε" is tested with the exact binomial tail p-value p(λ) = P[Bin(n_λ, ε) ≤ k_λ] (n_λ the
calibration episodes that stop at λ, k_λ the wrong ones among them); walking the grid
from the most to the least conservative λ and stopping at the first p(λ) > δ (fixed-
sequence testing) controls the family-wise error at δ, so the selected λ̂ satisfies
P(wrong | stop) ≤ ε with probability ≥ 1 − δ. It holds for new episodes exchangeable with
the calibration ones: the same preset, planner, VLM, interface and observation model,
seeds drawn from the same distribution. It says nothing about another preset or VLM, and
nothing about how often the robot stops (a stricter λ̂ stops later or not at all).
Because the planner does not depend on the threshold until it stops, one calibration
trajectory run to a very high threshold gives every λ's outcome exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry, parse_spec

__all__ = [
    "DEFAULT_LAMBDAS",
    "STOPPING_RULES",
    "RiskStop",
    "StopRule",
    "ThresholdSelection",
    "ThresholdStop",
    "binomial_tail_pvalue",
    "episode_outcomes",
    "make_stop_rule",
    "min_episodes_to_certify",
    "select_threshold",
]


class StopRule(Protocol):
    """Decides from the posterior's largest candidate probability whether to stop now."""

    name: str

    def should_stop(self, max_pi: float) -> bool: ...

    def get_params(self) -> dict[str, Any]: ...


#: Stopping rules by name (entry-point group ``vlmsearch.stopping_rules``).
STOPPING_RULES: Registry[Any] = Registry("stopping rule", "vlmsearch.stopping_rules")


def _unit(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ConfigError(f"{what} must be a number in (0, 1), got {x!r}")
    if not 0.0 < float(x) < 1.0:
        raise ConfigError(f"{what} must be in (0, 1), got {x!r}")
    return float(x)


@STOPPING_RULES.register("threshold")
class ThresholdStop:
    """Eq. 18: stop when max_j π(c_j) ≥ η."""

    name = "threshold"
    spec_positional = ("eta",)

    def __init__(self, eta: float = 0.95) -> None:
        self.eta = _unit(eta, "eta")

    def should_stop(self, max_pi: float) -> bool:
        return max_pi >= self.eta

    def get_params(self) -> dict[str, Any]:
        return {"eta": self.eta}


@STOPPING_RULES.register("risk")
class RiskStop:
    """Stop when max π ≥ λ̂, λ̂ certified for P(wrong | stop) ≤ ε (module docstring).

    `lam` comes from a stop-calibration file (`vlmsearch study calibrate-stop`); a spec without
    it cannot run, so the threshold in force is always recorded with the study.
    """

    name = "risk"
    spec_positional = ("eps",)

    def __init__(self, eps: float = 0.05, lam: float | None = None) -> None:
        self.eps = _unit(eps, "eps")
        if lam is None:
            raise ConfigError(
                f"risk:{self.eps:g} needs a calibrated threshold: run "
                "`vlmsearch study calibrate-stop` and pass its file with --stop-calibration"
            )
        if isinstance(lam, bool) or not isinstance(lam, int | float) or not 0 < lam <= 1:
            raise ConfigError(f"lam must be in (0, 1], got {lam!r}")
        self.lam = float(lam)

    def should_stop(self, max_pi: float) -> bool:
        return max_pi >= self.lam

    def get_params(self) -> dict[str, Any]:
        return {"eps": self.eps, "lam": self.lam}


def make_stop_rule(spec: str | None, eta: float) -> Any:
    """The rule of a ``search.stop`` spec; None is the paper's ``threshold`` at `eta`."""
    if spec is None or not str(spec).strip():
        return ThresholdStop(eta)
    name = str(spec).split(":", 1)[0].strip().lower()
    cls = STOPPING_RULES[name]
    s = parse_spec(str(spec), positional=tuple(getattr(cls, "spec_positional", ())))
    return STOPPING_RULES.make(s.name, **s.params)


# -- Learn-then-Test ---------------------------------------------------------------------------


def binomial_tail_pvalue(k: int, n: int, eps: float) -> float:
    """p = P[Bin(n, ε) ≤ k]: small when k wrong of n is unlikely if the error rate were ε."""
    if n == 0:
        return 1.0
    from scipy.stats import binom

    return float(binom.cdf(int(k), int(n), float(eps)))


def min_episodes_to_certify(eps: float, delta: float) -> int:
    """Fewest stopped, all-correct calibration episodes for which p ≤ δ: ⌈ln δ / ln(1 − ε)⌉."""
    return math.ceil(math.log(delta) / math.log1p(-eps))


def episode_outcomes(
    max_pi: Sequence[Sequence[float]],
    correct_if_declared: Sequence[Sequence[bool]],
    lambdas: Sequence[float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per λ: (stopped episodes, wrong among them, mean stop step) from full trajectories.

    `max_pi[e][t]` is episode e's max π after t moves (run without stopping), and
    `correct_if_declared[e][t]` whether declaring the argmax then would be right. At λ the
    episode stops at the first t with max π ≥ λ (it never stops if there is none).
    """
    lam = np.asarray(lambdas, dtype=np.float64)
    n_stop = np.zeros(lam.size, dtype=np.int64)
    n_wrong = np.zeros(lam.size, dtype=np.int64)
    t_sum = np.zeros(lam.size)
    for pis, oks in zip(max_pi, correct_if_declared, strict=True):
        p = np.asarray(pis, dtype=np.float64)
        ok = np.asarray(oks, dtype=bool)
        # running max: the first crossing of λ is where the running max first reaches it
        first = np.searchsorted(np.maximum.accumulate(p), lam, side="left")
        hit = first < p.size
        n_stop += hit
        n_wrong += hit & ~ok[np.minimum(first, p.size - 1)]
        t_sum += np.where(hit, first, 0)
    mean_t = np.where(n_stop > 0, t_sum / np.maximum(n_stop, 1), np.nan)
    return n_stop, n_wrong, mean_t


#: The a-priori λ grid, most conservative first: 1 − 10^u for u from −3.3 (λ ≈ 0.9995) to
#: log10(0.5), 120 steps. Fixed before seeing any data (fixed-sequence testing needs it):
#: posteriors of confident searches sit at 0.999+ (odds are clipped at 1e6), so the walk
#: starts where calibration episodes do stop.
DEFAULT_LAMBDAS = 1.0 - np.logspace(-3.3, np.log10(0.5), 120)


@dataclass(frozen=True)
class ThresholdSelection:
    """The Learn-then-Test result: λ̂ (None when nothing is certified) and the evidence."""

    lam: float | None
    eps: float
    delta: float
    lambdas: tuple[float, ...]
    n_stop: tuple[int, ...]
    n_wrong: tuple[int, ...]
    p_values: tuple[float, ...]
    n_episodes: int


def select_threshold(
    max_pi: Sequence[Sequence[float]],
    correct_if_declared: Sequence[Sequence[bool]],
    eps: float,
    delta: float,
    lambdas: Sequence[float] | None = None,
) -> ThresholdSelection:
    """Learn-then-Test with fixed-sequence testing over a decreasing λ grid (docstring).

    Returns the smallest λ of the certified prefix (the most permissive threshold whose
    conditional error is still certified ≤ ε at level δ), or ``lam=None`` when even the
    most conservative λ is not certified.
    """
    eps = _unit(eps, "eps")
    delta = _unit(delta, "delta")
    grid = (
        np.sort(np.asarray(lambdas, dtype=np.float64))[::-1]
        if lambdas is not None
        else DEFAULT_LAMBDAS
    )
    n_stop, n_wrong, _ = episode_outcomes(max_pi, correct_if_declared, grid.tolist())
    pvals = np.array(
        [binomial_tail_pvalue(k, n, eps) for k, n in zip(n_wrong, n_stop, strict=True)]
    )
    chosen: float | None = None
    for lam, p in zip(grid, pvals, strict=True):
        if p > delta:
            break
        chosen = float(lam)
    return ThresholdSelection(
        chosen,
        eps,
        delta,
        tuple(float(x) for x in grid),
        tuple(int(x) for x in n_stop),
        tuple(int(x) for x in n_wrong),
        tuple(float(x) for x in pvals),
        len(max_pi),
    )
