"""The per-step VLM query budget of a team (``team.max_queries_per_step``): a policy the
episode loop calls to fuse every robot's observation.

`Unlimited` (no cap, the default): robot by robot, each belief fuses its robot's
observation as a lone agent does (`Agent.observe`, its own query policy). `SharedBudget`:
every robot fuses its occupancy measurement (`Agent.sense`); the views its belief's query
policy would send (`Agent.choose_views`) are pooled over the team, and only the ``budget``
with the largest expected eq. 12 drop of one more answer (`Agent.look_gains`, on the
beliefs before this step's answers) are asked, at most one per object per belief; the
rest are skipped (their viewpoints count as used, as any skipped view). Ties go to the
lower robot index, then the earlier view. A shared budget keeps no view for later.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from vlmsearch.agent import Agent, KeptView
from vlmsearch.config import TeamConfig
from vlmsearch.numerics import quantize
from vlmsearch.vlm.perception_pipeline import SemanticObservation

__all__ = [
    "observe_with_budget",
]


class QueryBudget(Protocol):
    """How a team step's observations are fused: the episode loop's query step."""

    def observe(
        self,
        brains: Sequence[Agent],
        observations: Sequence[Mapping[str, Any]],
        before: Callable[[int], None],
    ) -> list[tuple[SemanticObservation, ...]]:
        """Fuse robot i's observation into ``brains[i]`` (one belief may serve several
        robots); return each robot's answers. `before(i)` is called before robot i's
        answers are fused (the loop's bookkeeping of what the others had ruled out)."""
        ...


class Unlimited:
    """No team cap: each robot's belief queries what its own query policy chooses."""

    def observe(
        self,
        brains: Sequence[Agent],
        observations: Sequence[Mapping[str, Any]],
        before: Callable[[int], None],
    ) -> list[tuple[SemanticObservation, ...]]:
        out = []
        for i, (b, o) in enumerate(zip(brains, observations, strict=True)):
            before(i)  # robot i's view of the others includes this step's earlier robots
            out.append(b.observe(o))
        return out


class SharedBudget:
    """At most `budget` VLM queries per team step, by semantic EIG (module docstring)."""

    def __init__(self, budget: int) -> None:
        self.budget = int(budget)

    def observe(
        self,
        brains: Sequence[Agent],
        observations: Sequence[Mapping[str, Any]],
        before: Callable[[int], None],
    ) -> list[tuple[SemanticObservation, ...]]:
        for i in range(len(brains)):
            before(i)  # everything is judged on the beliefs before this step's answers
        offers: list[tuple[float, int, int, KeptView]] = []
        for i, (b, o) in enumerate(zip(brains, observations, strict=True)):
            views = b.sense(o)
            if not views:
                continue
            looks = [(k.cell, k.distance) for k in views]
            chosen = b.choose_views(looks)
            gains = b.look_gains(looks)
            for n, (k, ask) in enumerate(zip(views, chosen, strict=True)):
                if ask:
                    offers.append((float(gains[n]), i, n, k))
                else:
                    b.skip_view(k.cell, k.position)
        offers.sort(key=lambda t: (-float(quantize(t[0])), t[1], t[2]))  # ties: robot, view
        asked: set[tuple[int, tuple[int, int]]] = set()
        answers: list[list[SemanticObservation]] = [[] for _ in brains]
        for _, i, _, k in offers:
            b = brains[i]
            key = (id(b), k.cell)
            if len(asked) < self.budget and key not in asked:
                asked.add(key)
                answers[i].append(b.perceive(k.cell, k.image, seed=k.seed, position=k.position))
            else:
                b.skip_view(k.cell, k.position)
        for b in brains:
            b.forget_kept_views()
        return [tuple(a) for a in answers]


def make_budget(team: TeamConfig) -> QueryBudget:
    """The query budget of a team section (``max_queries_per_step``; None: `Unlimited`)."""
    n = team.max_queries_per_step
    return Unlimited() if n is None else SharedBudget(int(n))


def observe_with_budget(
    brains: Sequence[Agent], observations: Sequence[Mapping[str, Any]], budget: int
) -> list[tuple[SemanticObservation, ...]]:
    """`SharedBudget(budget).observe` without the bookkeeping hook (tests, benchmarks)."""
    return SharedBudget(budget).observe(brains, observations, lambda i: None)
