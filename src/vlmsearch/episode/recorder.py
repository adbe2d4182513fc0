"""The episode recorder: one typed `StepRecord` per step, from the env and the team's beliefs.

It sits on the evaluation side: it reads the view log of the environment (blur, view
index, viewing distance) and the beliefs after each team step (answers, beliefs, the
chosen plans). A lone robot's record is the version-2 layout; a team's (K > 1) adds the
robots dimension (`records.RobotRecord`, each query's ``robot``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vlmsearch.agent import Agent
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.env.team import TeamSearchEnv, robot_name
from vlmsearch.records import (
    FirstPersonRecord,
    PosteriorRecord,
    QueryRecord,
    RobotRecord,
    StepRecord,
    encode_image,
    encode_occupancy,
)
from vlmsearch.team.agent import TeamAgent
from vlmsearch.util import image_digest
from vlmsearch.vlm.perception_pipeline import SemanticObservation
from vlmsearch.world.grid import Cell

__all__: list[str] = []

#: Hex digits of `util.image_digest` a trace records per view (`image_sha256`).
TRACE_DIGEST_DIGITS = 16


def _rounded(dists: Mapping[str, Any], digits: int = 4) -> dict[str, tuple[float, ...]]:
    return {k: tuple(round(float(x), digits) for x in v) for k, v in dists.items()}


def first_person(
    world: Any, position: Cell, crops: list[tuple[Cell, np.ndarray]]
) -> FirstPersonRecord | None:
    """The panorama and boxes the 3D world sensed at `position` this step (robot 0's) and
    the step's camera `crops` (every robot's), or None for a grid world."""
    frames = getattr(world, "frames", None)
    if frames is None or position not in frames:
        return None
    frame = frames[position]
    rgb = frame.panorama.rgb  # (V, H, W, 3)
    v, h, w = rgb.shape[:3]
    boxes = tuple(
        (int(d.view), tuple(float(x) for x in d.box), (int(c[0]), int(c[1])), d.entity is not None)
        for d, c in zip(frame.detections, frame.cells, strict=True)
    )
    strip = np.concatenate(list(rgb), axis=1)  # the views side by side, view 0 on the left
    return FirstPersonRecord(
        v,
        w,
        h,
        encode_image(strip, "JPEG"),
        boxes,  # type: ignore[arg-type]
        tuple((c, encode_image(img)) for c, img in crops),
    )


class Recorder:
    """Writes one typed `StepRecord` per team step (see the module docstring)."""

    def __init__(self, model: SemanticObservationModel, robots: int = 1) -> None:
        self.model = model
        self.robots = robots
        self.steps: list[StepRecord] = []
        #: The views an answer may still be about, with their camera logs, by (object cell,
        #: robot cell): this step's, and those a belief keeps for later (a threshold policy;
        #: under full sharing another robot's belief may ask about it). No two robots stand
        #: in one cell, so the key names one view.
        self._views: dict[tuple[Cell, Cell], tuple[Mapping[str, Any], Any]] = {}

    def _query(
        self,
        agent: Agent,
        answer: SemanticObservation,
        view: Mapping[str, Any],
        log: Any,
        robot: int | None,
    ) -> QueryRecord:
        dists = answer.distributions if answer.error is None else None
        cell = answer.cell
        return QueryRecord(
            cell=cell,
            query_index=int(log.index),
            blur=float(log.blur),
            quality=float(answer.quality),
            distributions=None
            if answer.distributions is None
            else {k: tuple(float(x) for x in v) for k, v in answer.distributions.items()},
            error=answer.error,
            vlm_seed=int(log.seed),
            image_sha256=image_digest(np.asarray(view["image"]), TRACE_DIGEST_DIGITS),
            weights=None
            if dists is None
            else {a: round(self.model.weight(a, answer.quality), 4) for a in dists},
            fused=_rounded(agent.semantic.fused(cell)) if cell in agent.semantic else None,
            distance=int(log.distance),
            robot=robot,
        )

    def record(
        self, env: TeamSearchEnv, team: TeamAgent, obs: Mapping[str, Mapping[str, Any]]
    ) -> StepRecord:
        """Record the team step whose observations `obs` the team has just fused (and
        planned on)."""
        lone = self.robots == 1
        robots: list[RobotRecord] = []
        queries: list[QueryRecord] = []
        crops: list[tuple[Cell, np.ndarray]] = []
        for i in range(self.robots):
            o, brain = obs[robot_name(i)], team.brain_of(i)
            position = (int(o["position"][0]), int(o["position"][1]))
            cells = brain.visibility.cells(position)  # in view: line of sight on a map
            det = np.asarray(o["detections"])[cells[:, 0], cells[:, 1]] == 1
            views = self._views
            logs = {lg.cell: lg for lg in env.last_views[i]}
            for v in o["views"]:
                cell = (int(v["cell"][0]), int(v["cell"][1]))
                views[(cell, position)] = (v, logs[cell])
                crops.append((cell, np.asarray(v["image"])))
            queries += [
                self._query(brain, a, *views[(a.cell, a.position)], None if lone else i)
                for a in team.last_answers[i]
            ]
            plan = team.last_plans[i]
            robots.append(
                RobotRecord(
                    position=position,
                    detections=tuple((int(x), int(y)) for x, y in cells[det]),
                    path=None
                    if plan is None
                    else (tuple((int(x), int(y)) for x, y in plan.path) or None),
                    move=None if plan is None else (int(plan.move[0]), int(plan.move[1])),
                )
            )
        shown = team.brains[team.declared_by or 0]
        ids, pi, pi0 = shown.posterior()
        plan = team.last_plans[0]
        planned = any(p is not None for p in team.last_plans)
        first = robots[0]
        rec = StepRecord(
            step=len(self.steps),
            position=first.position,
            detections=first.detections,
            object_cells=env.last_object_cells[0],
            queries=tuple(queries),
            occupancy=encode_occupancy(shown.spatial.probabilities),
            H_sp=shown.spatial.entropy(),
            H_sem=shown.semantic.entropy(),
            posterior=PosteriorRecord(
                tuple(((int(c[0]), int(c[1])), float(p)) for c, p in zip(ids, pi, strict=True)),
                float(pi0),
            ),
            path=first.path,
            move=first.move,
            I_sp=None if plan is None else plan.info.get("I_sp"),
            I_sem=None if plan is None else plan.info.get("I_sem"),
            score=None if plan is None else plan.info.get("score"),
            plan_ms=team.plan_ms[-1] if planned else None,
            robots=None if lone else tuple(robots),
            first_person=first_person(env.world, first.position, crops),
        )
        self.steps.append(rec)
        waiting = {(k.cell, k.position) for b in team.brains for k in b.kept_views}
        self._views = {key: v for key, v in self._views.items() if key in waiting}
        return rec
