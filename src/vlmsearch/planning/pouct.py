"""`pouct`: POUCT (Silver & Veness 2010) from pomdp-py over the same search task — optional.

A baseline from the field: pomdp-py's POUCT, the planner of its multi-object-search example,
run on a POMDP of our task (`planning.pouct_domain`: state = object cells, which one is the
target and the agent's belief along the history; actions = the 8 moves; observations = the
occupancy sensor and the calibrated semantic observation model; on a floor plan, the
map's feasible moves and the cells in line of sight; reward = the realized drop
of α·H^sp + β·H^sem, whose expectation is eq. 15's objective). Particles are drawn from our
spatial and semantic beliefs at every simulation; the tree is rebuilt every step (the agent
keeps its own beliefs, as for `eig`), and the shared stopping rule declares.

Parameters (validated here; a bad value raises `ConfigError`, one line at the CLI):

* ``budget_ms`` (> 0, default 100): wall-clock planning time per step. A time budget makes
  the number of simulations — and so the plan — depend on the machine and its load;
* ``num_sims`` (>= 1, default None): a fixed number of simulations per step instead of the
  budget — reproducible: the plan is then a function of the view and the planner's stream;
* ``max_depth`` (>= 1, default 5, the paper's H), ``exploration_const`` (UCB1's c >= 0,
  default 1.0 ≈ the spread of returns in bits), ``discount`` (in (0, 1], default 1: the
  undiscounted H-step objective), ``alpha``/``beta`` (the reward weights, default 0.5/0.5).

Needs ``pip install 'vlmsearch[pomdp]'`` (pomdp-py 1.3.x); without it, building the planner
raises `ConfigError` naming the extra.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.navigation import walled_plan

__all__ = [
    "pomdp_available",
    "require_pomdp",
]

MISSING = "planner 'pouct' needs the optional extra 'pomdp': pip install 'vlmsearch[pomdp]'"


def pomdp_available() -> bool:
    """Whether pomdp-py (the ``pomdp`` extra) can be imported."""
    try:
        return importlib.util.find_spec("pomdp_py") is not None
    except (ImportError, ValueError):
        return False


def require_pomdp() -> None:
    """Raise `ConfigError` naming the extra when pomdp-py is missing."""
    try:
        import pomdp_py  # noqa: F401
    except ImportError:
        raise ConfigError(MISSING) from None


def _positive(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) or x <= 0:
        raise ConfigError(f"pouct {what} must be a finite number > 0, got {x!r}")
    return float(x)


def _count(x: Any, what: str) -> int:
    bad = isinstance(x, bool) or not isinstance(x, int | float)
    if bad or not math.isfinite(x) or int(x) != x or int(x) < 1:
        raise ConfigError(f"pouct {what} must be an integer >= 1, got {x!r}")
    return int(x)


def _weight(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) or x < 0:
        raise ConfigError(f"pouct {what} must be a finite number >= 0, got {x!r}")
    return float(x)


@register_planner("pouct")
class POUCTPlanner:
    """pomdp-py POUCT over the search POMDP (see the module docstring)."""

    name = "pouct"
    display_name = "POUCT"

    def __init__(
        self,
        budget_ms: float = 100.0,
        max_depth: int = 5,
        exploration_const: float = 1.0,
        num_sims: int | None = None,
        discount: float = 1.0,
        alpha: float = 0.5,
        beta: float = 0.5,
    ) -> None:
        self.budget_ms = _positive(budget_ms, "budget_ms")
        self.max_depth = _count(max_depth, "max_depth")
        self.exploration_const = _weight(exploration_const, "exploration_const")
        self.num_sims = None if num_sims is None else _count(num_sims, "num_sims")
        self.discount = _positive(discount, "discount")
        if self.discount > 1.0:
            raise ConfigError(f"pouct discount must be in (0, 1], got {discount!r}")
        self.alpha = _weight(alpha, "alpha")
        self.beta = _weight(beta, "beta")
        if self.alpha + self.beta == 0.0:
            raise ConfigError("pouct alpha and beta cannot both be 0")
        require_pomdp()

    def reset(self) -> None:
        pass

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        if view.shape[0] * view.shape[1] == 1:
            return PlanResult((0, 0))
        plan = walled_plan(view)
        if plan is not None and not plan.feasible_moves(view.position):
            return PlanResult((0, 0))  # boxed in (the world refuses such a start)
        from vlmsearch.planning.pouct_domain import plan_pouct

        child = np.random.default_rng(int(rng.integers(2**63)))
        move, info = plan_pouct(
            view,
            child,
            budget_ms=self.budget_ms,
            num_sims=self.num_sims,
            max_depth=self.max_depth,
            exploration_const=self.exploration_const,
            discount=self.discount,
            alpha=self.alpha,
            beta=self.beta,
        )
        return PlanResult((int(move[0]), int(move[1])), info=info)
