"""A shared VLM query budget per team step (``team.max_queries_per_step``), by semantic EIG.

Each team step every robot fuses its occupancy measurement; the views its belief's query
policy would send (`Agent.choose_views`) are pooled over the team, and only the
``max_queries_per_step`` with the largest expected eq. 12 drop of one more answer
(`Agent.look_gains`, on the beliefs before this step's answers) are asked, at most one
per object per belief; the rest are skipped (their viewpoints count as used, as any
skipped view). Ties go to the lower robot index, then the earlier view.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vlmsearch.agent import KeptView, SemanticObservation
from vlmsearch.numerics import quantize
from vlmsearch.team.sharing import Brain
from vlmsearch.world.grid import as_cell
from vlmsearch.world.sensor import OccupancyObservation, footprint_cells

__all__ = ["observe_with_budget"]


def _offered(brain: Brain, obs: Mapping[str, Any]) -> list[KeptView]:
    """Fuse the occupancy part of one robot's observation; return the views it would query."""
    position = (int(obs["position"][0]), int(obs["position"][1]))
    cells = footprint_cells(position, brain.task.shape, brain.sensor.radius)
    detected = np.asarray(obs["detections"])[cells[:, 0], cells[:, 1]]
    views = tuple(obs["views"])
    occ = OccupancyObservation(
        position=position,
        cells=cells,
        detected=detected.astype(bool),
        object_cells=tuple(as_cell(v["cell"]) for v in views),
    )
    wanted = set(brain.observe_occupancy(occ))
    x, y = position
    return [
        KeptView(
            c, position, max(abs(c[0] - x), abs(c[1] - y)), np.asarray(v["image"]), int(v["seed"])
        )
        for c, v in ((as_cell(v["cell"]), v) for v in views)
        if c in wanted
    ]


def observe_with_budget(
    brains: Sequence[Brain], observations: Sequence[Mapping[str, Any]], budget: int
) -> list[tuple[SemanticObservation, ...]]:
    """Fuse every robot's observation (robot i into ``brains[i]``) under the shared budget;
    return each robot's answers."""
    offers: list[tuple[float, int, int, KeptView]] = []
    for i, (b, o) in enumerate(zip(brains, observations, strict=True)):
        views = _offered(b, o)
        if not views:
            continue
        looks = [(k.cell, k.distance) for k in views]
        chosen = b.choose_views(looks)
        gains = b.look_gains(looks)
        for n, (k, ask) in enumerate(zip(views, chosen, strict=True)):
            if ask:
                offers.append((float(gains[n]), i, n, k))
            else:
                b.position = k.position
                b.skip_view(k.cell)
    offers.sort(key=lambda t: (-float(quantize(t[0])), t[1], t[2]))  # ties by robot, view
    asked: set[tuple[int, tuple[int, int]]] = set()
    answers: list[list[SemanticObservation]] = [[] for _ in brains]
    for _, i, _, k in offers:
        b = brains[i]
        key = (id(b), k.cell)
        if len(asked) < budget and key not in asked:
            asked.add(key)
            answers[i].append(b.perceive(k.cell, k.image, seed=k.seed, position=k.position))
        else:
            b.position = k.position
            b.skip_view(k.cell)
    for b, o in zip(brains, observations, strict=True):
        b.position = (int(o["position"][0]), int(o["position"][1]))
        b.kept_views = []
        b.last_queries = ()
    return [tuple(a) for a in answers]
