"""The search agent: its beliefs, its planner and its query policy — observations only.

The agent never holds the world. It is told the task (grid bounds, start, description,
N) and then receives observation objects only: occupancy detections
(`world.sensor.OccupancyObservation`) and camera images of detected objects, which it
turns into attribute distributions with its own VLM (`perceive`). It names candidates by
their cell, never by a world id.

**Views and queries.** After each occupancy measurement the camera delivers a view of every
*real object detected in view* within its range (``sensor.imaging_radius``) — except from a
robot cell it already imaged that object from (unless ``requery_same_cell``). Which views
go to the VLM is the query policy's choice (``search.query_policy``,
`planning.query_policy`): ``every`` view (the paper's), or those whose next answer is worth
it (``selective``, ``budget``, ``cost``), judged by the expected drop of eq. 12 that one
more answer brings, on the beliefs before the step's answers; the planner's semantic EIG
counts the same looks (`AgentView.query_policy`). A skipped view fuses nothing; like a
query whose answer cannot be parsed (`QueryResult.error`, counted as failed, fusing nothing:
a candidate is discovered with its first successful answer), its viewpoint counts as used.
A view a threshold policy (``selective``, ``cost``) skips is kept (`KeptView`; not under
``requery_same_cell``, where the camera images it again) and judged again at every later
step with the new views: a candidate ruled out early may become worth asking about once
the others are ruled out too. ``budget`` drops the views it does not take.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vlmsearch.belief.count import (
    CountPrior,
    count_posterior,
    count_weights,
    make_count_prior,
    poisson_binomial,
    undiscovered_mass,
)
from vlmsearch.belief.errors import BeliefError
from vlmsearch.belief.identity import odds
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.belief.semantic import SemanticBelief
from vlmsearch.belief.spatial import SpatialBelief
from vlmsearch.config import BlurConfig, SearchConfig, SensorConfig, parse_candidate_count
from vlmsearch.numerics import argmax_first
from vlmsearch.planning.base import AgentView, Planner, PlanResult
from vlmsearch.planning.query_policy import (
    QueryPolicy,
    look_gain_model,
    make_query_policy,
    next_look_decision_values,
    next_look_gains,
)
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.planning.stopping import make_stop_rule
from vlmsearch.vlm.perception_pipeline import Perception, SemanticObservation
from vlmsearch.world.actions import Action, Declare, Move
from vlmsearch.world.grid import Cell, as_cell
from vlmsearch.world.sensor import OccupancyObservation
from vlmsearch.world.simulator import Task
from vlmsearch.world.visibility import visibility

__all__ = [
    "Agent",
    "KeptView",
]


@dataclass(frozen=True)
class KeptView:
    """A camera view the agent holds: offered to the query policy now, or skipped by a
    threshold policy and kept to be offered again at later steps."""

    cell: Cell
    position: Cell  # the robot cell it was taken from
    distance: int  # Chebyshev distance from there to the object
    image: np.ndarray
    seed: int


@dataclass
class _Stats:
    vlm_queries: int = 0
    failed_queries: int = 0
    #: Views the query policy did not send to the VLM.
    skipped_views: int = 0
    plan_ms: list[float] = field(default_factory=list)


class Agent:
    """Beliefs + planner + query policy. Receives observations, returns moves and queries.

    Parameters
    ----------
    task:             the task statement (grid, start, description, N); what the agent
                      believes about N is ``search.candidate_count`` (``known``: task.n_total;
                      ``assumed:K``: K, raised to N_t past it; ``unknown``: inferred from
                      ``search.count_prior`` and the occupancy belief, `belief.count`).
    planner:          a registered planner (`planning.make_planner`).
    sensor:           the agent's model of its occupancy sensor.
    search:           horizon, η and the query policy (``query_policy``: a bad spec raises
                      `ConfigError` here).
    observation_model: the semantic observation model (reliability weights and EIG).
    perception:       the VLM pipeline used on camera images (None: distributions must be
                      handed in with `observe_semantic`).
    rng:              the planner's random stream used by `act` (default: seed 0).
    blur:             the agent's model of its camera's blur (range and distance slope), for
                      the planner (None: `BlurConfig()`, no distance blur).
    """

    def __init__(
        self,
        task: Task,
        planner: Planner,
        *,
        sensor: SensorConfig,
        search: SearchConfig,
        observation_model: SemanticObservationModel,
        perception: Perception | None = None,
        rng: np.random.Generator | None = None,
        blur: BlurConfig | None = None,
    ) -> None:
        self.task = task
        self.blur = blur if blur is not None else BlurConfig()
        self.planner = planner
        self.sensor = sensor
        self.search = search
        self.stop_rule = make_stop_rule(search.stop, search.eta)
        self.query_policy: QueryPolicy = make_query_policy(search.query_policy)
        self.observation_model = observation_model
        self.perception = perception
        mode, k = parse_candidate_count(search.candidate_count)
        self.count_mode = mode
        #: The known map: candidates lie only on its free cells (walls: p = 0 for certain).
        self.known_map = task.known_map
        #: What the sensor sees from each cell (line of sight on a map, `world.visibility`).
        self.visibility = visibility(self.known_map, sensor.radius)
        free = None if task.floor_plan is None else self.known_map.free
        n_cells = task.shape[0] * task.shape[1] if free is None else self.known_map.n_free
        self._n_cells = n_cells
        #: The count prior under ``unknown`` (docs/unknown_count.md), else None.
        self.count_prior: CountPrior | None = None
        told = task.n_total if k is None else k
        prior_map = None
        if mode == "unknown":
            self.count_prior = make_count_prior(search.count_prior, n_cells)
            told = self.count_prior.n_max
            prior_map = np.full(task.shape, self.count_prior.mean / n_cells)
        if free is not None:  # the prior spreads N over the free cells; walls are empty
            rho = (self.count_prior.mean if self.count_prior is not None else told) / n_cells
            prior_map = np.where(free, min(rho, 1.0), 0.0)
        self.spatial = SpatialBelief(
            task.shape, told, sensor.p_detect, sensor.p_false_alarm, prior=prior_map
        )
        self._rho0 = float(self.spatial.p[task.start[0], task.start[1]])
        self.semantic = SemanticBelief(
            task.vocabulary,
            task.description,
            told,
            observation_model.weight,
            grow=mode == "assumed",
        )
        self._update_count()
        self.position: Cell = task.start
        self.steps = 0
        self.queried_from: dict[Cell, frozenset[Cell]] = {}
        self.stats = _Stats()
        #: The answers fused and the plan chosen by the last `act` (for recorders).
        self.last_queries: tuple[SemanticObservation, ...] = ()
        self.last_plan: PlanResult | None = None
        self._posterior: tuple[tuple[Cell, ...], np.ndarray, float] | None = None
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._look_gain: SemanticGainModel | None = None
        #: Views skipped by a threshold policy, asked about once their gain passes it.
        self.kept_views: list[KeptView] = []
        planner.reset()

    # -- the environment API -------------------------------------------------------------------

    def observe(self, obs: Mapping[str, Any]) -> tuple[SemanticObservation, ...]:
        """Fuse one `SearchEnv` observation: the occupancy detections, then the views.

        Each camera view the query policy chooses is sent to the agent's VLM (`perceive`)
        and fused (eq. 7), the others are skipped (`skip_view`); the answers are returned
        (and kept in `last_queries`).
        """
        new = self.sense(obs)
        policy = self.policy_now()
        offered = new + self.kept_views
        chosen = self.choose_views([(k.cell, k.distance) for k in offered], policy)
        asked, kept = [], []
        for i, (k, ask) in enumerate(zip(offered, chosen, strict=True)):
            if ask:
                asked.append(k)
            elif i >= len(new):
                kept.append(k)  # a kept view still waiting
            else:
                self.skip_view(k.cell)
                if policy.keeps_skipped and not self.search.requery_same_cell:
                    kept.append(k)
        # the step's questions go out together (concurrently where the perception has a
        # pool); their answers are fused in the order asked, as `perceive` one by one would
        replies = self._replies([(k.image, k.seed) for k in asked])
        answers = [
            self._fuse_reply(k.cell, k.image, k.position, reply)
            for k, reply in zip(asked, replies, strict=True)
        ]
        self.kept_views = kept
        self.last_queries = tuple(answers)
        return self.last_queries

    def sense(self, obs: Mapping[str, Any]) -> list[KeptView]:
        """Fuse the occupancy part of one `SearchEnv` observation (eq. 3–5); return its
        camera views the agent may query now (not yet judged by the query policy).

        The first half of `observe`; a team's shared query budget (`team.budget`) calls it
        and then chooses among the views of every robot.
        """
        position = (int(obs["position"][0]), int(obs["position"][1]))
        det = np.asarray(obs["detections"])
        cells = self.visibility.cells(position)  # the footprint, in line of sight on a map
        detected = det[cells[:, 0], cells[:, 1]]
        if np.any(detected < 0):
            # the 3D world's views leave some footprint cells unobserved (the camera's own
            # cell, cells below the frame): only the cells observed are fused; the grid's
            # sensor always covers the whole footprint
            seen = detected >= 0
            cells, detected = cells[seen], detected[seen]
        views = tuple(obs["views"])
        occ = OccupancyObservation(
            position=position,
            cells=cells,
            detected=detected.astype(bool),
            object_cells=tuple((int(v["cell"][0]), int(v["cell"][1])) for v in views),
        )
        wanted = set(self.observe_occupancy(occ))
        x, y = position
        return [
            KeptView(c, position, max(abs(c[0] - x), abs(c[1] - y)), np.asarray(v["image"]), s)
            for c, v, s in ((as_cell(v["cell"]), v, int(v["seed"])) for v in views)
            if c in wanted
        ]

    def act(self, obs: Mapping[str, Any], rng: np.random.Generator | None = None) -> Action:
        """Observe, then decide: `Declare` the argmax once max π ≥ η (eq. 18–19), else plan
        (eq. 15) and return the first `Move` of the chosen path."""
        self.observe(obs)
        if self.confident():
            self.last_plan = None
            return Declare(self.declaration()[0])
        self.last_plan = self.plan(rng if rng is not None else self._rng)
        return Move(int(self.last_plan.move[0]), int(self.last_plan.move[1]))

    # -- observations -------------------------------------------------------------------------

    def observe_occupancy(self, obs: OccupancyObservation) -> list[Cell]:
        """Fuse one occupancy measurement (eq. 3–5); return the cells to query now (policy)."""
        self.position = (int(obs.position[0]), int(obs.position[1]))
        self.spatial.update(obs.cells, obs.detected)
        self._update_count()
        wanted = []
        reach = self.sensor.imaging_radius
        for c in obs.object_cells:
            cell = (int(c[0]), int(c[1]))
            if max(abs(cell[0] - self.position[0]), abs(cell[1] - self.position[1])) > reach:
                continue  # beyond the camera's range (the environment sends no view of it)
            if self.search.requery_same_cell or self.position not in self.queried_from.get(
                cell, frozenset()
            ):
                wanted.append(cell)
        return wanted

    def policy_now(self) -> QueryPolicy:
        """The query policy in force (``cost`` reads the backend's tokens per query so far)."""
        p = self.perception
        tokens = None
        if p is not None and self.stats.vlm_queries > 0:
            tokens = (p.prompt_tokens + p.completion_tokens) / self.stats.vlm_queries
        return self.query_policy.resolved(tokens)

    def _look_gain_model(self) -> Any:
        """The agent's own one-look gain model (built at the first use, its own stream)."""
        if self._look_gain is None:
            sem = self.semantic
            self._look_gain = look_gain_model(
                self.observation_model,
                sem.described_attributes,
                sem.described_targets,
                self.blur,
                self.sensor.imaging_radius,
                _child_stream(self._rng),
                k_max=int(getattr(self.query_policy, "lookahead", 1)),
            )
        return self._look_gain

    def look_gains(self, looks: list[tuple[Cell, int]]) -> np.ndarray:
        """Expected eq. 12 drop (bits) of one more answer per look (object cell, viewing
        distance) on the current beliefs (`planning.query_policy.next_look_gains`)."""
        state = SemanticState.from_belief(self.semantic, self.queried_from)
        return next_look_gains(self._look_gain_model(), state, looks)

    def look_values(self, looks: list[tuple[Cell, int]], policy: QueryPolicy) -> np.ndarray:
        """What `policy` judges the looks by: the expected eq. 12 drop (`look_gains`), or
        for a decision-aware policy (``value = "decision"``: ``decisive``) the expected rise
        of max π (`planning.query_policy.next_look_decision_values`)."""
        if getattr(policy, "value", "entropy") != "decision":
            return self.look_gains(looks)
        state = SemanticState.from_belief(self.semantic, self.queried_from)
        return next_look_decision_values(self._look_gain_model(), state, looks)

    def choose_views(
        self, looks: list[tuple[Cell, int]], policy: QueryPolicy | None = None
    ) -> list[bool]:
        """Which of the offered looks (object cell, viewing distance) to query: the policy's
        choice (default: the one in force now), at most one per object (a kept view and a
        new one may show the same object)."""
        policy = policy if policy is not None else self.policy_now()
        room = self.semantic.can_discover()
        discovery = np.array([room and c not in self.semantic for c, _ in looks], dtype=bool)
        if not policy.wants_gains(len(looks)):
            return [bool(x) for x in policy.select(np.zeros(len(looks)), discovery)]
        gains = self.look_values(looks, policy)
        best: dict[Cell, int] = {}  # one question per object and step: its most valuable look
        for i in np.flatnonzero(policy.select(gains, discovery)):
            cell = looks[int(i)][0]
            if cell not in best or gains[i] > gains[best[cell]]:
                best[cell] = int(i)
        asked = set(best.values())
        return [i in asked for i in range(len(looks))]

    def skip_view(self, cell: Cell, position: Cell | None = None) -> None:
        """Leave a view unasked: nothing is fused, but the viewpoint is used (no re-image).

        `position`: the robot cell the view was taken from (default: the current one)."""
        cell = (int(cell[0]), int(cell[1]))
        at = self.position if position is None else as_cell(position)
        self.stats.skipped_views += 1
        self.queried_from[cell] = self.queried_from.get(cell, frozenset()) | {at}

    def forget_kept_views(self) -> None:
        """Drop the views a threshold policy kept (a team's shared budget keeps none)."""
        self.kept_views = []

    def perceive(
        self, cell: Cell, image: np.ndarray, *, seed: int, position: Cell | None = None
    ) -> SemanticObservation:
        """Ask the agent's VLM about the camera image of the object at `cell`, then fuse it.

        `position`: the robot cell the image was taken from (default: the current one; a
        kept view was taken earlier)."""
        (reply,) = self._replies([(image, seed)])
        return self._fuse_reply(cell, image, position, reply)

    def _replies(
        self, items: list[tuple[np.ndarray, int]]
    ) -> list[tuple[dict[str, np.ndarray] | None, str | None, str]]:
        if not items:
            return []
        if self.perception is None:
            raise RuntimeError("this agent has no perception pipeline")
        many = getattr(self.perception, "query_many", None)
        if many is None:  # a perception of one's own with `query` only
            return [self.perception.query(image, seed) for image, seed in items]
        return list(many(items))

    def _fuse_reply(
        self,
        cell: Cell,
        image: np.ndarray,
        position: Cell | None,
        reply: tuple[dict[str, np.ndarray] | None, str | None, str],
    ) -> SemanticObservation:
        assert self.perception is not None
        dists, err, raw = reply
        at = self.position if position is None else as_cell(position)
        obs = SemanticObservation(cell, at, dists, self.perception.quality(image), err, raw)
        self.observe_semantic(obs)
        return obs

    def observe_semantic(self, obs: SemanticObservation, *, own: bool = True) -> None:
        """Fuse one VLM answer (eq. 7) with reliability from the observation model.

        `own=False`: another robot's answer (a team's shared evidence): fused the same way,
        under this agent's count model, but not counted as a query of this agent."""
        cell = (int(obs.cell[0]), int(obs.cell[1]))
        self.stats.vlm_queries += own
        self.queried_from[cell] = self.queried_from.get(cell, frozenset()) | {obs.position}
        if obs.error is not None or obs.distributions is None:
            self.stats.failed_queries += own
            return
        new = cell not in self.semantic
        if new and not self.semantic.can_discover():
            if self.count_prior is not None:
                raise BeliefError(
                    f"{self.semantic.n_discovered + 1} candidates exceed the count prior's "
                    f"support (N <= {self.count_prior.n_max}, {self.count_prior.spec})"
                )
            self.stats.failed_queries += own  # more objects than N: cannot be a candidate
            return
        self.semantic.update(cell, obs.distributions, obs.quality)
        if new:
            self._update_count()
        self._posterior = None

    def observe_looks(self, cells: np.ndarray, detected: np.ndarray) -> None:
        """Fuse another robot's occupancy measurement (eq. 3–5: one more look at each of
        `cells`), updating the count belief as the agent's own measurements do."""
        self.spatial.update(cells, detected)
        self._update_count()

    def _update_count(self) -> None:
        """Under ``unknown``: the undiscovered block (m, c) of `belief.count` from the
        occupancy of the cells without a discovered candidate and the count prior."""
        if self.count_prior is None:
            return
        p = self._open_occupancy()
        self.semantic.undiscovered = undiscovered_mass(
            self.count_prior, p, self.semantic.n_discovered, self._rho0, self._n_cells
        )
        self._posterior = None

    def _open_occupancy(self) -> np.ndarray:
        """The occupancy belief with the discovered candidates' cells at 0 (they are
        occupied for certain and counted in N_t): what the undiscovered count is read from."""
        p = np.array(self.spatial.p, dtype=np.float64)
        for c in self.semantic.candidate_ids:
            p[c[0], c[1]] = 0.0
        return p

    def count_belief(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(N values, p(N | data)) of eq. C2 (`belief.count`) under ``unknown``, else None."""
        if self.count_prior is None:
            return None
        p = self._open_occupancy()
        n_t = self.semantic.n_discovered
        pb = poisson_binomial(p, max(self.count_prior.n_max - n_t, 0))
        n, p_sp = count_posterior(self.count_prior, pb, n_t, self._rho0, self._n_cells)
        o = odds(self.semantic.compatibilities())
        return n, count_weights(o, n, p_sp)

    # -- decisions ------------------------------------------------------------------------------

    def view(self) -> AgentView:
        return AgentView(
            position=self.position,
            shape=self.task.shape,
            step=self.steps,
            spatial=self.spatial,
            semantic=self.semantic,
            queried_from=self.queried_from,
            sensor=self.sensor,
            observation_model=self.observation_model,
            horizon=self.search.horizon,
            requery_same_cell=self.search.requery_same_cell,
            blur=self.blur,
            query_policy=self.policy_now(),
            floor_plan=self.task.floor_plan,
        )

    def plan(self, rng: np.random.Generator) -> PlanResult:
        """Choose the next move (timed); the world executes it."""
        t0 = time.perf_counter()
        result = self.planner.plan(self.view(), rng)
        self.stats.plan_ms.append((time.perf_counter() - t0) * 1e3)
        self.steps += 1
        return result

    def posterior(self) -> tuple[tuple[Cell, ...], np.ndarray, float]:
        """Eq. 10–11 identity posterior (ids, π, π∅), cached until the next fused answer."""
        if self._posterior is None:
            self._posterior = self.semantic.posterior()
        return self._posterior

    def declaration(self) -> tuple[Cell | None, float]:
        """Eq. 19: the candidate cell with the largest π and that π (None before any)."""
        ids, pi, _ = self.posterior()
        if not ids:
            return None, 0.0
        j = argmax_first(pi)  # quantized, ties to the first discovered (`numerics`)
        return as_cell(ids[j]), float(pi[j])

    def confident(self) -> bool:
        """The stopping rule (eq. 18 by default: max_j π(c_j) >= η; `search.stop`)."""
        return bool(self.stop_rule.should_stop(self.declaration()[1]))


def _child_stream(rng: np.random.Generator) -> np.random.Generator:
    """An independent stream spawned from `rng` without drawing from it (its draws unchanged)."""
    try:
        return rng.spawn(1)[0]
    except (TypeError, ValueError):  # a generator without a seed sequence
        return np.random.default_rng(0)
