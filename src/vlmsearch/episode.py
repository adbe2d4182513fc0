"""One search-and-identify episode (paper §IV–V): a short loop over env, agent and recorder.

    obs = env.reset(seed)                  # sense from the start cell, camera views
    loop: action = agent.act(obs)          # fuse detections + VLM answers, then declare or plan
          recorder.record(...)             # typed trace record of the step (optional)
          Declare -> stop (eq. 19);  Move -> obs = env.step(move)
          after T_max moves the env truncates: the agent fuses the last view, then stops

The declaration is the argmax of π (eq. 19); it counts as converged when π ≥ η (eq. 18).
Only here, on the evaluation side, is the declared cell mapped to a true candidate id.

**Query policy**: the camera images every real object detected in view, except from a
robot cell it already imaged that object from (``SearchConfig.requery_same_cell`` = False,
the paper preset); the agent queries its VLM about the views its query policy chooses
(``search.query_policy``: every view by default; `vlmsearch.planning.query_policy`). A
false alarm yields no view. Failed answers are counted in `failed_queries` and fuse
nothing; `vlm_queries` counts the queries made, not the views delivered.

**Random streams** are those of `vlmsearch.world.simulator` (one seed spawns the
scenario, sensor, camera, VLM and planner streams), so every condition run with the same
seed sees the same environment and, as far as its path allows, the same images.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.agent import Agent, Perception, SemanticObservation
from vlmsearch.belief.observation_model import SemanticObservationModel, default_observation_model
from vlmsearch.config import BackendConfig, Preset, VLMConfig
from vlmsearch.env.core import SearchEnv
from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import check_run_params, make_planner, parse_planner
from vlmsearch.records import (
    OCCUPANCY_ENCODING,
    TRACE_FORMAT,
    TRACE_VERSION,
    PosteriorRecord,
    QueryRecord,
    StepRecord,
    Trace,
    TraceHeader,
    encode_occupancy,
)
from vlmsearch.util import image_digest as _digest
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.world.actions import Declare
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_cells
from vlmsearch.world.simulator import Task, World

__all__ = [
    "OCCUPANCY_ENCODING",
    "TRACE_FORMAT",
    "TRACE_VERSION",
    "EpisodeResult",
    "Recorder",
    "World",
    "check_episode",
    "default_backend",
    "encode_occupancy",
    "image_digest",
    "run_episode",
    "trace_records",
    "write_trace",
]


def image_digest(image: np.ndarray) -> str:
    """Short SHA-256 (16 hex digits) of an image's shape, dtype and pixels (trace records)."""
    return _digest(image, 16)


@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one episode. `declared_id`/`target_id` are world ids (evaluation only).

    With ``record_trace``, `trace` holds the typed step records and `header` the trace
    header (configuration, task, ground truth); `trace_records` gives the file's JSON.
    """

    converged: bool
    correct: bool
    steps: int
    declared_id: int | None
    target_id: int
    candidates_discovered: int
    target_seen: bool
    vlm_queries: int
    failed_queries: int
    plan_ms_median: float
    plan_ms_max: float
    plan_ms_total: float
    vlm_requests: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    vlm_retries: int = 0
    vlm_wait_s: float = 0.0
    declared_cell: tuple[int, int] | None = None
    declared_probability: float = 0.0
    seed: int = 0
    planner: str = ""
    planner_params: dict[str, Any] = field(default_factory=dict)
    preset: str = ""
    interface: str = ""
    trace: tuple[StepRecord, ...] | None = None
    header: TraceHeader | None = None

    def to_dict(self, *, include_trace: bool = False) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k not in ("header", "trace")}
        d["declared_cell"] = None if self.declared_cell is None else list(self.declared_cell)
        if include_trace:
            d["trace"] = None if self.trace is None else [s.to_dict() for s in self.trace]
        return d


@lru_cache(maxsize=8)
def default_backend(vlm: VLMConfig, backend: BackendConfig | None = None) -> Any:
    """The VLM a preset with these `vlm` and `backend` sections runs when no backend is given.

    `vlm.query.build_vlm`, as the studies and the command line build it, so
    `run_episode(preset, seed=S)` and `vlmsearch episode --preset ... --seed S` run one
    VLM. Built once per pair of sections (the embedded VLM precomputes prototypes).
    """
    from vlmsearch.vlm.query import build_vlm

    return build_vlm(Preset("backend", vlm=vlm, backend=backend or BackendConfig()))


@lru_cache(maxsize=8)
def _default_model(vocabulary_name: str) -> SemanticObservationModel:
    return default_observation_model(get_vocabulary(vocabulary_name), 0)


def _rounded(dists: Mapping[str, Any], digits: int = 4) -> dict[str, tuple[float, ...]]:
    return {k: tuple(round(float(x), digits) for x in v) for k, v in dists.items()}


class Recorder:
    """Writes one typed `StepRecord` per step from the env (camera details) and the agent.

    It sits on the evaluation side: it reads the view log of the environment (blur, view
    index, viewing distance) and the agent's state after each `act` (answers, beliefs, the
    chosen plan).
    """

    def __init__(self, model: SemanticObservationModel) -> None:
        self.model = model
        self.steps: list[StepRecord] = []
        #: The views an answer may still be about, with their camera logs, by (object cell,
        #: robot cell): this step's, and those the agent keeps for later (a threshold policy).
        self._views: dict[tuple[Cell, Cell], tuple[Mapping[str, Any], Any]] = {}

    def _query(
        self, agent: Agent, answer: SemanticObservation, view: Mapping[str, Any], log: Any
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
            image_sha256=image_digest(np.asarray(view["image"])),
            weights=None
            if dists is None
            else {a: round(self.model.weight(a, answer.quality), 4) for a in dists},
            fused=_rounded(agent.semantic.fused(cell)) if cell in agent.semantic else None,
            distance=int(log.distance),
        )

    def record(self, env: SearchEnv, agent: Agent, obs: Mapping[str, Any]) -> StepRecord:
        """Record the step whose observation `obs` the agent has just fused (and planned on)."""
        position = (int(obs["position"][0]), int(obs["position"][1]))
        cells = footprint_cells(position, agent.task.shape, agent.sensor.radius)
        det = np.asarray(obs["detections"])[cells[:, 0], cells[:, 1]] == 1
        logs = {lg.cell: lg for lg in env.last_views}
        for v in obs["views"]:
            cell = (int(v["cell"][0]), int(v["cell"][1]))
            self._views[(cell, position)] = (v, logs[cell])
        ids, pi, pi0 = agent.posterior()
        plan = agent.last_plan
        rec = StepRecord(
            step=len(self.steps),
            position=position,
            detections=tuple((int(x), int(y)) for x, y in cells[det]),
            object_cells=env.last_object_cells,
            queries=tuple(
                self._query(agent, a, *self._views[(a.cell, a.position)])
                for a in agent.last_queries
            ),
            occupancy=encode_occupancy(agent.spatial.probabilities),
            H_sp=agent.spatial.entropy(),
            H_sem=agent.semantic.entropy(),
            posterior=PosteriorRecord(
                tuple(((int(c[0]), int(c[1])), float(p)) for c, p in zip(ids, pi, strict=True)),
                float(pi0),
            ),
            path=None if plan is None else (tuple((int(x), int(y)) for x, y in plan.path) or None),
            move=None if plan is None else (int(plan.move[0]), int(plan.move[1])),
            I_sp=None if plan is None else plan.info.get("I_sp"),
            I_sem=None if plan is None else plan.info.get("I_sem"),
            score=None if plan is None else plan.info.get("score"),
            plan_ms=None if plan is None else agent.stats.plan_ms[-1],
        )
        self.steps.append(rec)
        waiting = {(k.cell, k.position) for k in agent.kept_views}
        self._views = {key: v for key, v in self._views.items() if key in waiting}
        return rec


def _task_entry(task: Task) -> dict[str, Any]:
    d = task.description
    entry = {
        "shape": [int(task.shape[0]), int(task.shape[1])],
        "start": [int(task.start[0]), int(task.start[1])],
        # attribute -> value; a weighted description: its acceptable values joined by "|"
        "description": d.as_dict()
        if d.is_crisp
        else {a: "|".join(w) for a, w in d.weights().items()},
        "description_text": d.text(),
        "vocabulary": task.vocabulary.to_dict(),
        "n_total": int(task.n_total),
    }
    if not d.is_crisp:
        entry["description_weights"] = d.weights()
    return entry


def _start(
    preset: Preset,
    planner_name: str,
    params: dict[str, Any],
    seed: int,
    backend: Any,
    interface: Any,
    observation_model: SemanticObservationModel | None,
    query_pool: Any,
) -> tuple[SearchEnv, Any, Agent, Any, SemanticObservationModel]:
    """The episode's world, first observation and agent (no backend: no perception)."""
    env = SearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    task = env.task
    model = observation_model or _default_model(task.vocabulary.name)
    model.check_vocabulary(task.vocabulary)
    iface = get_interface(interface if interface is not None else preset.search.interface)
    perception = (
        None
        if backend is None
        else Perception(backend, iface, attribute_queries(task.vocabulary), pool=query_pool)
    )
    agent = Agent(
        task,
        make_planner(planner_name, **params),
        sensor=preset.sensor,
        search=preset.search,
        observation_model=model,
        perception=perception,
        rng=env.world.planner_rng(),
        blur=preset.blur,
    )
    return env, obs, agent, iface, model


def _planner(
    preset: Preset, planner_name: str | None, planner_params: Mapping[str, Any] | None
) -> tuple[str, dict[str, Any]]:
    """(name, params) of the planner: the one named, else the preset's ``planner.spec``."""
    check_run_params(planner_params or {}, "planner_params")  # the horizon: search.horizon
    if planner_name is None:
        name, params = parse_planner(preset.planner.spec)
        return name, {**params, **dict(planner_params or {})}
    return planner_name, dict(planner_params or {})


def check_episode(
    preset: Preset,
    planner_name: str | None = None,
    planner_params: Mapping[str, Any] | None = None,
    seed: int = 0,
    *,
    interface: Any = None,
    observation_model: SemanticObservationModel | None = None,
) -> None:
    """Raise what `run_episode` would raise before its first step (`ConfigError`), do nothing.

    Builds the episode's world for `seed` and its agent exactly as `run_episode` does (the
    count prior on this grid, the stop rule, the query policy, the planner, the observation
    model against the vocabulary) without a VLM and without a step: a few milliseconds.
    Studies call it for every setting before they write a file, so a setting that only a
    world can check fails before `config.json` exists. A team preset is checked as one of
    its robots (the team's own settings are checked by `TeamConfig`).
    """
    if preset.team.robots != 1:
        preset = replace(preset, team=replace(preset.team, robots=1, starts=None))
    name, params = _planner(preset, planner_name, planner_params)
    _start(preset, name, params, seed, None, interface, observation_model, None)


def run_episode(
    preset: Preset,
    planner_name: str | None = None,
    planner_params: Mapping[str, Any] | None = None,
    seed: int = 0,
    *,
    backend: Any = None,
    interface: Any = None,
    observation_model: SemanticObservationModel | None = None,
    record_trace: bool = False,
    query_pool: Any = None,
) -> EpisodeResult:
    """Run one seeded episode; see the module docstring for the loop, policy and streams.

    `query_pool` (a `concurrent.futures.Executor`) sends the queries of one step
    concurrently (remote backends); the answers are fused in the same order either way.

    A preset and a seed determine the episode: ``run_episode(preset, seed=S)`` runs the
    preset's planner (``planner.spec``; `planner_name`/`planner_params` override it, as a
    study's condition does) and `backend` defaults to the preset's VLM (`default_backend`
    of its `backend` and `vlm` sections: what `vlmsearch episode` runs), `interface` to
    the preset's (Direct-Score), `observation_model` to `default_observation_model` of the
    preset's vocabulary. With `record_trace`, the result
    carries typed trace records (`StepRecord`: position, detections, queries with blur,
    quality, answer, image digest, weights and fused belief, the occupancy map, entropies,
    the identity posterior, and the plan chosen from there).
    """
    if preset.team.robots != 1:
        raise ConfigError(
            f"team.robots={preset.team.robots}: a team runs with vlmsearch.team.run_team_episode "
            "(`vlmsearch episode` or `team-study`), this loop runs one robot"
        )
    planner_name, params = _planner(preset, planner_name, planner_params)
    backend = backend if backend is not None else default_backend(preset.vlm, preset.backend)
    env, obs, agent, iface, model = _start(
        preset, planner_name, params, seed, backend, interface, observation_model, query_pool
    )
    recorder = Recorder(model) if record_trace else None
    while True:
        action = agent.act(obs)
        if recorder is not None:
            recorder.record(env, agent, obs)
        if isinstance(action, Declare):
            env.step(action)
            break
        obs, _, _, truncated, _ = env.step(action)
        if truncated:  # T_max moves: the last view still counts, then stop
            agent.observe(obs)
            agent.last_plan = None
            if recorder is not None:
                recorder.record(env, agent, obs)
            break
    return _result(env, agent, preset, planner_name, params, iface.name, model, seed, recorder)


def _result(
    env: SearchEnv,
    agent: Agent,
    preset: Preset,
    planner_name: str,
    params: dict[str, Any],
    interface: str,
    model: SemanticObservationModel,
    seed: int,
    recorder: Recorder | None,
) -> EpisodeResult:
    world = env.world
    declared_cell, prob = agent.declaration()
    converged = agent.confident()  # the stopping rule fired (eq. 18 by default)
    declared_id = world.candidate_id(declared_cell)
    plan_ms = np.asarray(agent.stats.plan_ms) if agent.stats.plan_ms else np.zeros(1)
    perception = agent.perception
    header = None
    if recorder is not None:
        header = TraceHeader(
            preset=preset.to_dict(),
            seed=int(seed),
            planner=planner_name,
            planner_params=params,
            interface=interface,
            observation_model=model.source,
            task=_task_entry(agent.task),  # what the agent was told ...
            scenario=world.scenario.to_dict(),  # ... and the truth, for evaluation only
        )
    return EpisodeResult(
        converged=bool(converged),
        correct=bool(converged and declared_id == world.scenario.target_id),
        steps=int(agent.steps),
        declared_id=declared_id,
        target_id=int(world.scenario.target_id),
        candidates_discovered=int(agent.semantic.n_discovered),
        target_seen=bool(env.target_seen),
        vlm_queries=int(agent.stats.vlm_queries),
        failed_queries=int(agent.stats.failed_queries),
        plan_ms_median=float(np.median(plan_ms)),
        plan_ms_max=float(plan_ms.max()),
        plan_ms_total=float(plan_ms.sum()),
        vlm_requests=perception.requests if perception else 0,
        prompt_tokens=perception.prompt_tokens if perception else 0,
        completion_tokens=perception.completion_tokens if perception else 0,
        vlm_retries=perception.retries if perception else 0,
        vlm_wait_s=perception.wait_s if perception else 0.0,
        declared_cell=declared_cell,
        declared_probability=float(prob),
        seed=int(seed),
        planner=planner_name,
        planner_params=params,
        preset=preset.name,
        interface=interface,
        trace=None if recorder is None else tuple(recorder.steps),
        header=header,
    )


def episode_trace(result: EpisodeResult) -> Trace:
    """The typed `Trace` of an episode run with ``record_trace=True`` (result in the header)."""
    if result.trace is None or result.header is None:
        raise ConfigError("this episode was run without record_trace=True")
    return Trace(replace(result.header, result=result.to_dict()), result.trace)


def trace_records(result: EpisodeResult) -> list[dict[str, Any]]:
    """The trace as JSON objects: a header (config, task, scenario, result), one per step."""
    return episode_trace(result).records()


def write_trace(result: EpisodeResult, path: Path | str) -> Path:
    """Write a replay file: JSON Lines, a header (config, scenario, result), one line per step."""
    return episode_trace(result).write(path)
