"""Evidence sharing between robots: every measurement and VLM answer once, never twice.

A robot's evidence is kept as `Evidence` records — one occupancy measurement (the cells in
view and which fired) or one VLM answer — each with a unique id (robot, step, index). A
`Brain` (an `Agent` holding one robot's beliefs, or the team's under full sharing) fuses a
record at most once: `Brain.fuse` returns False and changes nothing for an id it holds.
Sharing evidence, not posteriors, is what keeps a fused belief from counting anything
twice: fusing another robot's posterior would count the common prior and everything the
two had already exchanged again.

**Sharing policies** (``team.sharing``, `make_sharing`): the episode loop asks its policy
how many beliefs a team of K keeps (`SharingPolicy.n_brains`) and hands it every team
step's evidence (`SharingPolicy.after_observe`): `FullSharing` (one belief, nothing to
exchange), `NoSharing` (one per robot, nothing exchanged), `PeriodicSharing` (one per
robot; every M team steps each fuses the others' records it does not hold yet).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vlmsearch.agent import Agent
from vlmsearch.config import TeamConfig
from vlmsearch.vlm.perception_pipeline import SemanticObservation

__all__: list[str] = []


@dataclass(frozen=True)
class Evidence:
    """One piece of a robot's evidence: an occupancy look (`cells`, `detected`) or an answer."""

    id: tuple[int, int, int]  # (robot, team step, index within the step)
    cells: np.ndarray | None = None
    detected: np.ndarray | None = None
    answer: SemanticObservation | None = None


class Brain(Agent):
    """An `Agent` that also fuses other robots' `Evidence`, each record exactly once."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        #: Ids of every evidence record in this belief (own ones included).
        self.fused_ids: set[tuple[int, int, int]] = set()
        #: This brain's own evidence, in order, for the others to fuse.
        self.own: list[Evidence] = []

    def record_own(self, ev: Evidence) -> None:
        """Note evidence this brain gathered itself (already in its beliefs)."""
        self.fused_ids.add(ev.id)
        self.own.append(ev)

    def fuse(self, ev: Evidence) -> bool:
        """Fuse another robot's evidence record; False (and nothing changes) if already held.

        An answer is fused as `observe_semantic` fuses the brain's own (eq. 7), under this
        brain's count model (``search.candidate_count``: a candidate joins while the belief
        has room for one, `SemanticBelief.can_discover`), but is not counted as a query of
        this brain (the other robot asked it); its viewpoint counts as used. An occupancy
        record is one more look at each of its cells (eq. 3–5), and under ``unknown`` moves
        the count belief as the brain's own looks do.
        """
        if ev.id in self.fused_ids:
            return False
        self.fused_ids.add(ev.id)
        if ev.cells is not None and ev.detected is not None:
            self.observe_looks(ev.cells, ev.detected)
        if ev.answer is not None:
            self.observe_semantic(ev.answer, own=False)
        return True


class SharingPolicy(Protocol):
    """How a team's robots share beliefs: the episode loop's sharing step."""

    #: The ``team.sharing`` spec it implements (``full``, ``none``, ``periodic:M``).
    name: str

    def n_brains(self, k: int) -> int:
        """How many beliefs a team of `k` robots keeps (1: one shared, k: one each)."""
        ...

    def after_observe(
        self,
        step: int,
        brains: Sequence[Brain],
        observations: Sequence[Mapping[str, Any]],
        answers: Sequence[tuple[SemanticObservation, ...]],
    ) -> None:
        """Called once every robot fused team step `step`'s observation (robot i into
        ``brains[i]``) and got `answers[i]`: share what the policy shares."""
        ...


class FullSharing:
    """One belief fed by every robot's detections and answers, robot 0 first."""

    name = "full"

    def n_brains(self, k: int) -> int:
        return 1

    def after_observe(
        self, step: int, brains: Sequence[Brain], observations: Any, answers: Any
    ) -> None:
        return None


class NoSharing:
    """One belief per robot; nothing is exchanged."""

    name = "none"

    def n_brains(self, k: int) -> int:
        return k

    def after_observe(
        self, step: int, brains: Sequence[Brain], observations: Any, answers: Any
    ) -> None:
        return None


class PeriodicSharing:
    """One belief per robot; every `period` team steps each fuses the others' evidence."""

    def __init__(self, period: int) -> None:
        self.period = int(period)
        self.name = f"periodic:{self.period}"

    def n_brains(self, k: int) -> int:
        return k

    def after_observe(
        self,
        step: int,
        brains: Sequence[Brain],
        observations: Sequence[Mapping[str, Any]],
        answers: Sequence[tuple[SemanticObservation, ...]],
    ) -> None:
        for i, (b, o, ans) in enumerate(zip(brains, observations, answers, strict=True)):
            pos = (int(o["position"][0]), int(o["position"][1]))
            cells = b.visibility.cells(pos)  # in view: line of sight on a map
            det = np.asarray(o["detections"])[cells[:, 0], cells[:, 1]] == 1
            b.record_own(Evidence((i, step, 0), cells=cells, detected=det))
            for j, a in enumerate(ans, start=1):
                b.record_own(Evidence((i, step, j), answer=a))
        if step > 0 and step % self.period == 0:
            exchange(brains)


def exchange(brains: Sequence[Brain]) -> int:
    """Every brain fuses the others' evidence it does not hold yet; the records fused."""
    n = 0
    for b in brains:
        for other in brains:
            if other is not b:
                n += sum(b.fuse(ev) for ev in other.own)
    return n


def make_sharing(team: TeamConfig) -> SharingPolicy:
    """The sharing policy of a team section (``periodic:1`` is full sharing)."""
    period = team.sharing_period
    if period is None:
        return NoSharing()
    if period == 1:
        return FullSharing()
    return PeriodicSharing(period)
