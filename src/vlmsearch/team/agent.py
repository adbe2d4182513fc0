"""`TeamAgent`: K robots, their beliefs under a sharing mode, and their joint plan.

Sharing (``team.sharing``):

* ``full`` — one `Brain` (spatial + semantic belief) fed by every robot's detections and
  VLM answers, robot 0 first; the team declares once its posterior reaches η;
* ``none`` — one `Brain` per robot, nothing exchanged; the team stops as soon as any
  robot's posterior reaches η (that robot declares its argmax);
* ``periodic:M`` — one `Brain` per robot; every M team steps each fuses the others'
  evidence records it does not hold yet (`team.sharing`: evidence, never posteriors, each
  record once).

Planning (``team.planning``): ``coordinated`` (sequential greedy EIG given the paths the
earlier robots chose, `planning.coordinated`) or ``independent``. A one-robot team with
full sharing is the single-robot `Agent` step for step.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from vlmsearch.agent import Perception
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import BlurConfig, SearchConfig, SensorConfig, TeamConfig
from vlmsearch.env.team import robot_name
from vlmsearch.planning.base import Planner, PlanResult
from vlmsearch.planning.coordinated import plan_team
from vlmsearch.team.budget import observe_with_budget
from vlmsearch.team.sharing import Brain, Evidence
from vlmsearch.world.actions import Action, Declare, Move
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_cells
from vlmsearch.world.simulator import Task

__all__ = ["RESOLVED_BELOW", "TeamAgent"]

#: A candidate counts as resolved (ruled out) for a belief once its π falls below this.
RESOLVED_BELOW = 0.01


class TeamAgent:
    """The team's beliefs and decisions; it sees only the robots' observations."""

    def __init__(
        self,
        tasks: Sequence[Task],
        planners: Sequence[Planner],
        *,
        team: TeamConfig,
        sensor: SensorConfig,
        search: SearchConfig,
        observation_model: SemanticObservationModel,
        perception: Callable[[], Perception | None],
        rng: np.random.Generator,
        blur: BlurConfig | None = None,
    ) -> None:
        self.k = len(tasks)
        self.team = team
        self.period = team.sharing_period
        self.sensor = sensor
        self.planners = list(planners)
        self.rng = rng
        n_brains = 1 if self.period == 1 else self.k

        def brain(i: int) -> Brain:
            return Brain(
                tasks[i],
                self.planners[i],
                sensor=sensor,
                search=search,
                observation_model=observation_model,
                perception=perception(),
                rng=rng,
                blur=blur,
            )

        self.brains = [brain(i) for i in range(n_brains)]
        for p in self.planners[n_brains:]:
            p.reset()
        self.positions: list[Cell] = [t.start for t in tasks]
        self.steps = 0
        self.declared_by: int | None = None
        #: Queries about a candidate another robot's belief had already ruled out.
        self.redundant_queries = 0
        self.last_plans: list[PlanResult | None] = [None] * self.k
        self.last_answers: list[tuple[Any, ...]] = [() for _ in range(self.k)]
        self.plan_ms: list[float] = []

    def brain_of(self, i: int) -> Brain:
        return self.brains[0] if len(self.brains) == 1 else self.brains[i]

    # -- observations ---------------------------------------------------------------------------

    def observe(self, obs: Mapping[str, Mapping[str, Any]]) -> None:
        """Fuse every robot's observation into its belief (robot 0 first), then share."""
        observations = [obs[robot_name(i)] for i in range(self.k)]
        budget = self.team.max_queries_per_step
        if budget is not None:  # a shared budget: views pooled over the team, by EIG
            before = [self._ruled_out_elsewhere(i) for i in range(self.k)]
            answered = observe_with_budget(
                [self.brain_of(i) for i in range(self.k)], observations, int(budget)
            )
        else:  # in turn: robot i's "ruled out elsewhere" includes this step's earlier robots
            before, answered = [], []
            for i, o in enumerate(observations):
                before.append(self._ruled_out_elsewhere(i))
                answered.append(self.brain_of(i).observe(o))
        for i, (o, answers) in enumerate(zip(observations, answered, strict=True)):
            b = self.brain_of(i)
            self.positions[i] = (int(o["position"][0]), int(o["position"][1]))
            self.last_answers[i] = answers
            self.redundant_queries += sum(1 for a in answers if a.cell in before[i])
            if self.period is not None and self.period > 1:
                pos = self.positions[i]
                cells = footprint_cells(pos, b.task.shape, self.sensor.radius)
                det = np.asarray(o["detections"])[cells[:, 0], cells[:, 1]] == 1
                b.record_own(Evidence((i, self.steps, 0), cells=cells, detected=det))
                for j, a in enumerate(answers, start=1):
                    b.record_own(Evidence((i, self.steps, j), answer=a))
        p = self.period
        if p is not None and p > 1 and self.steps > 0 and self.steps % p == 0:
            self.exchange()

    def exchange(self) -> int:
        """Every brain fuses the others' evidence it does not hold yet; the records fused."""
        n = 0
        for b in self.brains:
            for other in self.brains:
                if other is not b:
                    n += sum(b.fuse(ev) for ev in other.own)
        return n

    def _ruled_out_elsewhere(self, i: int) -> set[Cell]:
        """Candidates some other robot's belief has ruled out but robot i's has not."""
        if len(self.brains) == 1:
            return set()
        own = self.brains[i]
        ids, pi, _ = own.posterior()
        live = {c for c, p in zip(ids, pi, strict=True) if p >= RESOLVED_BELOW}
        out: set[Cell] = set()
        for j, b in enumerate(self.brains):
            if j != i:
                ids_j, pi_j, _ = b.posterior()
                out |= {c for c, p in zip(ids_j, pi_j, strict=True) if p < RESOLVED_BELOW}
        return {c for c in out if c in live or c not in own.semantic}

    # -- decisions ------------------------------------------------------------------------------

    def confident_robot(self) -> int | None:
        """The first robot whose belief meets the stopping rule (None: none does)."""
        for i in range(len(self.brains)):
            if self.brains[i].confident():
                return i
        return None

    def act(self, obs: Mapping[str, Mapping[str, Any]]) -> dict[str, Action]:
        """Observe, then declare (any belief at η) or plan every robot's next move."""
        self.observe(obs)
        who = self.confident_robot()
        if who is not None:
            self.declared_by = who
            self.last_plans = [None] * self.k
            cell = self.brains[who].declaration()[0]
            return {robot_name(i): Declare(cell) for i in range(self.k)}
        views = [
            replace(self.brain_of(i).view(), position=self.positions[i], step=self.steps)
            for i in range(self.k)
        ]
        t0 = time.perf_counter()
        plans = plan_team(
            self.planners, views, self.rng, coordinated=self.team.planning == "coordinated"
        )
        self.plan_ms.append((time.perf_counter() - t0) * 1e3)
        for b in self.brains:
            b.steps += 1
        self.steps += 1
        self.last_plans = list(plans)
        return {
            robot_name(i): Move(*(p.move if p is not None else (0, 0))) for i, p in enumerate(plans)
        }

    def finish(self, obs: Mapping[str, Mapping[str, Any]]) -> None:
        """Fuse the last observations after truncation (the episode stops after them)."""
        self.observe(obs)
        self.last_plans = [None] * self.k

    def declaration(self) -> tuple[Cell | None, float]:
        """The declaring belief's (or robot 0's, or the best robot's) argmax and π."""
        if self.declared_by is not None:
            return self.brains[self.declared_by].declaration()
        best = max(self.brains, key=lambda b: b.declaration()[1])
        return best.declaration()

    @property
    def vlm_queries(self) -> int:
        return sum(b.stats.vlm_queries for b in self.brains)

    @property
    def failed_queries(self) -> int:
        return sum(b.stats.failed_queries for b in self.brains)
