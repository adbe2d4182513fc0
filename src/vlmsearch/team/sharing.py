"""Evidence sharing between robots: every measurement and VLM answer once, never twice.

A robot's evidence is kept as `Evidence` records — one occupancy measurement (the cells in
view and which fired) or one VLM answer — each with a unique id (robot, step, index). A
`Brain` (an `Agent` holding one robot's beliefs, or the team's under full sharing) fuses a
record at most once: `Brain.fuse` returns False and changes nothing for an id it holds.
Sharing evidence, not posteriors, is what keeps a fused belief from counting anything
twice: fusing another robot's posterior would count the common prior and everything the
two had already exchanged again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlmsearch.agent import Agent, SemanticObservation

__all__ = ["Brain", "Evidence"]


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

        An answer is fused as `observe_semantic` fuses the brain's own (eq. 7) but is not
        counted as a query of this brain (the other robot asked it); its viewpoint counts as
        used. An occupancy record is one more look at each of its cells (eq. 3–5).
        """
        if ev.id in self.fused_ids:
            return False
        self.fused_ids.add(ev.id)
        if ev.cells is not None and ev.detected is not None:
            self.spatial.update(ev.cells, ev.detected)
        a = ev.answer
        if a is not None:
            cell = (int(a.cell[0]), int(a.cell[1]))
            self.queried_from[cell] = self.queried_from.get(cell, frozenset()) | {a.position}
            room = cell in self.semantic or self.semantic.n_discovered < self.task.n_total
            if a.error is None and a.distributions is not None and room:
                self.semantic.update(cell, a.distributions, a.quality)
                self._posterior = None
        return True
