"""`TeamAgent`: K robots, their beliefs under a sharing policy, and their joint plan.

It is what the episode loop (`episode.run_episode`) drives for any K, a lone robot (K = 1,
one belief, no cap) included. Each team step it calls two policies chosen from the preset's
team section:

* the **query budget** (``team.max_queries_per_step``, `team.budget`): how every robot's
  observation is fused — each robot's belief as a lone agent's (`Unlimited`), or the
  team's views pooled under one cap (`SharedBudget`);
* the **sharing policy** (``team.sharing``, `team.sharing`): ``full`` — one `Brain`
  fed by every robot's detections and VLM answers, robot 0 first; ``none`` — one `Brain`
  per robot, nothing exchanged, the team stops as soon as any robot's posterior reaches
  η (that robot declares its argmax); ``periodic:M`` — one `Brain` per robot, every M team
  steps each fuses the others' evidence records it does not hold yet (each record once).

Planning (``team.planning``): ``coordinated`` (sequential greedy EIG given the paths the
earlier robots chose, `planning.coordinated`) or ``independent``; a lone robot plans as
the single-robot `Agent` does, step for step.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import BlurConfig, SearchConfig, SensorConfig, TeamConfig
from vlmsearch.env.team import robot_name
from vlmsearch.planning.base import Planner, PlanResult
from vlmsearch.planning.coordinated import plan_team, team_planner
from vlmsearch.team.budget import QueryBudget, make_budget
from vlmsearch.team.sharing import Brain, SharingPolicy, make_sharing
from vlmsearch.vlm.perception_pipeline import Perception, SemanticObservation
from vlmsearch.world.actions import Action, Declare, Move
from vlmsearch.world.grid import Cell
from vlmsearch.world.simulator import Task

__all__ = [
    "RESOLVED_BELOW",
]

#: A candidate counts as resolved (ruled out) for a belief once its π falls below this.
RESOLVED_BELOW = 0.01


class TeamAgent:
    """The team's beliefs and decisions; it sees only the robots' observations.

    `sharing` and `budget` default to the policies of `team` (`make_sharing`,
    `make_budget`); pass objects of one's own to try another policy."""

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
        sharing: SharingPolicy | None = None,
        budget: QueryBudget | None = None,
    ) -> None:
        self.k = len(tasks)
        self.team = team
        self.sharing = sharing if sharing is not None else make_sharing(team)
        self.budget = budget if budget is not None else make_budget(team)
        self.sensor = sensor
        # a lone robot plans as the single-robot agent; a team's EIG plans around claims
        self.planners = [team_planner(p) for p in planners] if self.k > 1 else list(planners)
        self.rng = rng
        n_brains = self.sharing.n_brains(self.k)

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
        #: The queries each robot's views sent.
        self.robot_queries = [0] * self.k
        self.last_plans: list[PlanResult | None] = [None] * self.k
        self.last_answers: list[tuple[SemanticObservation, ...]] = [() for _ in range(self.k)]
        #: Wall-clock planning time of every team step (ms; all robots together).
        self.plan_ms: list[float] = []

    def brain_of(self, i: int) -> Brain:
        return self.brains[0] if len(self.brains) == 1 else self.brains[i]

    # -- observations ---------------------------------------------------------------------------

    def observe(self, obs: Mapping[str, Mapping[str, Any]]) -> None:
        """Fuse every robot's observation (the budget policy), then share (the sharing policy)."""
        observations = [obs[robot_name(i)] for i in range(self.k)]
        brains = [self.brain_of(i) for i in range(self.k)]
        before: list[set[Cell]] = []
        answered = self.budget.observe(
            brains, observations, lambda i: before.append(self._ruled_out_elsewhere(i))
        )
        for i, (o, answers) in enumerate(zip(observations, answered, strict=True)):
            self.positions[i] = (int(o["position"][0]), int(o["position"][1]))
            self.last_answers[i] = answers
            self.robot_queries[i] += len(answers)
            self.redundant_queries += sum(1 for a in answers if a.cell in before[i])
        self.sharing.after_observe(self.steps, brains, observations, answered)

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
        """The declaring belief's (or the best robot's) argmax and π."""
        if self.declared_by is not None:
            return self.brains[self.declared_by].declaration()
        best = max(self.brains, key=lambda b: b.declaration()[1])
        return best.declaration()

    def exchange(self) -> int:
        """Every brain fuses the others' evidence it does not hold yet (`sharing.exchange`)."""
        from vlmsearch.team.sharing import exchange

        return exchange(self.brains)

    # -- accounting -----------------------------------------------------------------------------

    @property
    def vlm_queries(self) -> int:
        return sum(b.stats.vlm_queries for b in self.brains)

    @property
    def failed_queries(self) -> int:
        return sum(b.stats.failed_queries for b in self.brains)

    def usage(self) -> dict[str, float]:
        """The team's VLM accounting (requests, tokens, retries, wait), summed over beliefs."""
        ps = [b.perception for b in self.brains if b.perception is not None]
        keys = ("requests", "prompt_tokens", "completion_tokens", "retries")
        out: dict[str, float] = {k: int(sum(getattr(p, k) for p in ps)) for k in keys}
        out["wait_s"] = float(sum(p.wait_s for p in ps))
        return out
