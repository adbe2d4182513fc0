"""One search-and-identify episode (paper §IV–V): one loop for one robot or a team of K.

    obs = env.reset(seed)                  # every robot senses from its start cell
    loop: actions = team.act(obs)          # fuse detections + VLM answers (query budget,
                                           # sharing), then declare or plan every robot
          recorder.record(...)             # typed trace record of the step (optional)
          Declare -> stop (eq. 19);  moves -> obs = env.step(moves)  (simultaneous)
          after T_max team steps the env truncates: the beliefs fuse the last views, stop

K = ``preset.team.robots`` (1 by default: the paper's lone robot). The environment is
`env.team.TeamSearchEnv` (PettingZoo's parallel API), the decisions `team.TeamAgent`, which
calls two policies chosen from the preset's team section: the query budget
(``team.max_queries_per_step``, `team.budget`) and the sharing policy (``team.sharing``,
`team.sharing`). With K = 1 there is one belief and no cap, and every step is the
single-robot `Agent`'s (`Agent.observe`, then declare or plan). The declaration is the
argmax of π (eq. 19); it counts as converged when π ≥ η (eq. 18). Only on the evaluation
side (`episode.result`) is the declared cell mapped to a true candidate id.

**Query policy**: the camera images every real object detected in view, except from a
robot cell it already imaged that object from (``SearchConfig.requery_same_cell`` = False,
the paper preset); each belief queries its VLM about the views its query policy chooses
(``search.query_policy``: every view by default; `vlmsearch.planning.query_policy`). A
false alarm yields no view. Failed answers are counted in `failed_queries` and fuse
nothing; `vlm_queries` counts the queries made, not the views delivered.

**Random streams** are those of `vlmsearch.world.simulator` (one seed spawns the
scenario, sensor, camera, VLM and planner streams), so every condition run with the same
seed sees the same environment and, as far as its path allows, the same images.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import Preset
from vlmsearch.env.team import TeamSearchEnv, robot_name
from vlmsearch.episode.recorder import TRACE_DIGEST_DIGITS, Recorder
from vlmsearch.episode.result import (
    EpisodeResult,
    default_backend,
    default_model,
    episode_trace,
    task_entry,
    trace_records,
    write_trace,
)
from vlmsearch.planning.base import (
    check_horizon,
    check_run_params,
    make_planner,
    parse_planner,
)
from vlmsearch.records import SINGLE_TRACE_VERSION, TRACE_VERSION, TraceHeader, map_entry
from vlmsearch.team.agent import TeamAgent
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import Declare

__all__ = [
    "TRACE_DIGEST_DIGITS",
    "EpisodeResult",
    "Recorder",
    "check_episode",
    "default_backend",
    "drive_episode",
    "episode_trace",
    "run_episode",
    "start_episode",
    "trace_records",
    "write_trace",
]

#: The former private name of `episode.result.default_model` (benchmarks import it).
_default_model = default_model


def _start(
    preset: Preset,
    planner_name: str,
    params: dict[str, Any],
    seed: int,
    backend: Any,
    interface: Any,
    observation_model: SemanticObservationModel | None,
    query_pool: Any,
) -> tuple[TeamSearchEnv, Any, TeamAgent, Any, SemanticObservationModel]:
    """The episode's world, first observations and team (no backend: no perception)."""
    env = TeamSearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    tasks = [env.task(i) for i in range(env.n_robots)]
    model = observation_model or default_model(tasks[0].vocabulary.name)
    model.check_vocabulary(tasks[0].vocabulary)
    iface = get_interface(interface if interface is not None else preset.search.interface)
    queries = attribute_queries(tasks[0].vocabulary)

    def perception() -> Perception | None:
        return None if backend is None else Perception(backend, iface, queries, pool=query_pool)

    planners = [make_planner(planner_name, **params) for _ in tasks]
    for p in planners[:1]:  # every robot plans with the same planner
        check_horizon(p, preset.search.horizon)
        check_world = getattr(p, "check_world", None)  # optional: the map can rule it out
        if callable(check_world):
            for task in tasks:
                check_world(task.known_map, task.start, preset.search.horizon)
    team = TeamAgent(
        tasks,
        planners,
        team=preset.team,
        sensor=preset.sensor,
        search=preset.search,
        observation_model=model,
        perception=perception,
        rng=env.world.planner_rng(),
        blur=planner_blur(preset),
    )
    return env, obs, team, iface, model


def planner_blur(preset: Preset) -> Any:
    """The blur model the agent plans with: the preset's, but with no distance blur in the
    3D world (``world.engine=miniworld``: its crops are not blurred with distance, so a
    planner predicting ``blur.distance_slope`` there would model a camera that is not)."""
    if preset.world.engine == "miniworld" and preset.blur.distance_slope > 0.0:
        return replace(preset.blur, distance_slope=0.0)
    return preset.blur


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
    env = _start(preset, name, params, seed, None, interface, observation_model, None)[0]
    env.close()  # a 3D world holds a GL context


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
    """Run one seeded episode of ``preset.team.robots`` robots; see the module docstring.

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
    the identity posterior, and the plan chosen from there; a team's every robot too).
    """
    planner_name, params, (env, obs, team, iface, model) = _open(
        preset,
        planner_name,
        planner_params,
        seed,
        backend,
        interface,
        observation_model,
        query_pool,
    )
    recorder = Recorder(model, env.n_robots) if record_trace else None
    drive_episode(env, obs, team, recorder)
    result = _result(env, team, preset, planner_name, params, iface.name, model, seed, recorder)
    env.close()  # a 3D world frees its scene (the grid's holds nothing)
    return result


def start_episode(
    preset: Preset,
    planner_name: str | None = None,
    planner_params: Mapping[str, Any] | None = None,
    seed: int = 0,
    *,
    backend: Any = None,
    interface: Any = None,
    observation_model: SemanticObservationModel | None = None,
) -> tuple[TeamSearchEnv, Any, TeamAgent]:
    """(environment, first observations, team) of the episode `run_episode` would run.

    For scripts that step an episode themselves and then look at its state (the beliefs in
    ``team.brain_of(0)``, the truth in ``env.world``): `drive_episode` runs it to its end
    exactly as `run_episode` does, so the state it leaves is that of the trial a study
    records for the same preset, planner and seed (``docs/scale/ceiling.py`` uses it).
    Arguments as `run_episode`'s.
    """
    _, _, (env, obs, team, _, _) = _open(
        preset, planner_name, planner_params, seed, backend, interface, observation_model, None
    )
    return env, obs, team


def _open(
    preset: Preset,
    planner_name: str | None,
    planner_params: Mapping[str, Any] | None,
    seed: int,
    backend: Any,
    interface: Any,
    observation_model: SemanticObservationModel | None,
    query_pool: Any,
) -> tuple[
    str, dict[str, Any], tuple[TeamSearchEnv, Any, TeamAgent, Any, SemanticObservationModel]
]:
    """(planner name, params, `_start`'s world and team) with the preset's defaults filled
    in (planner spec, VLM backend): what `run_episode` and `start_episode` both build."""
    name, params = _planner(preset, planner_name, planner_params)
    backend = backend if backend is not None else default_backend(preset.vlm, preset.backend)
    started = _start(preset, name, params, seed, backend, interface, observation_model, query_pool)
    return name, params, started


def drive_episode(
    env: TeamSearchEnv, obs: Any, team: TeamAgent, recorder: Recorder | None = None
) -> None:
    """Step an episode (`start_episode`) until a declaration or T_max, as `run_episode` does."""
    lead = robot_name(0)
    while True:
        actions = team.act(obs)
        if recorder is not None:
            recorder.record(env, team, obs)
        if isinstance(actions[lead], Declare):
            env.step(actions)
            break
        obs, _, _, truncated, _ = env.step(actions)
        if truncated[lead]:  # T_max team steps: the last views still count, then stop
            team.finish(obs)
            if recorder is not None:
                recorder.record(env, team, obs)
            break


def _result(
    env: TeamSearchEnv,
    team: TeamAgent,
    preset: Preset,
    planner_name: str,
    params: dict[str, Any],
    interface: str,
    model: SemanticObservationModel,
    seed: int,
    recorder: Recorder | None,
) -> EpisodeResult:
    world = env.world
    k = env.n_robots
    declared_cell, prob = team.declaration()
    # the stopping rule fired (eq. 18 by default): a team's declaration, or any belief after
    # the last views
    lone = k == 1
    converged = team.confident_robot() is not None if lone else (
        team.declared_by is not None or team.confident_robot() is not None
    )  # fmt: skip
    declared_by = team.declared_by if not lone else (0 if converged else None)
    declared_id = world.candidate_id(declared_cell)
    plan_ms = np.asarray(team.plan_ms) if team.plan_ms else np.zeros(1)
    usage = team.usage()
    header = None
    if recorder is not None:
        t = preset.team
        header = TraceHeader(
            preset=preset.to_dict(),
            seed=int(seed),
            planner=planner_name,
            planner_params=params,
            interface=interface,
            observation_model=model.source,
            task=task_entry(team.brain_of(0).task),  # what the agent was told ...
            map=map_entry(team.brain_of(0).task.floor_plan),  # ... its map (None: open grid)
            scenario=world.scenario.to_dict(),  # ... and the truth, for evaluation only
            robots=k,
            team=None
            if lone
            else {
                "sharing": t.sharing,
                "planning": t.planning,
                "max_queries_per_step": t.max_queries_per_step,
                "starts": [list(c) for c in env.starts],
            },
            version=header_version(k),
        )
    return EpisodeResult(
        converged=bool(converged),
        correct=bool(converged and declared_id == world.scenario.target_id),
        steps=int(team.steps),
        declared_id=declared_id,
        target_id=int(world.scenario.target_id),
        candidates_discovered=max(int(b.semantic.n_discovered) for b in team.brains),
        target_seen=bool(env.target_seen),
        vlm_queries=int(team.vlm_queries),
        failed_queries=int(team.failed_queries),
        plan_ms_median=float(np.median(plan_ms)),
        plan_ms_max=float(plan_ms.max()),
        plan_ms_total=float(plan_ms.sum()),
        vlm_requests=int(usage["requests"]),
        prompt_tokens=int(usage["prompt_tokens"]),
        completion_tokens=int(usage["completion_tokens"]),
        vlm_retries=int(usage["retries"]),
        vlm_wait_s=float(usage["wait_s"]),
        declared_cell=declared_cell,
        declared_probability=float(prob),
        seed=int(seed),
        planner=planner_name,
        planner_params=params,
        preset=preset.name,
        interface=interface,
        trace=None if recorder is None else tuple(recorder.steps),
        header=header,
        robots=k,
        sharing=preset.team.sharing,
        planning=preset.team.planning,
        robot_steps=int(team.steps * k),
        declared_by=declared_by,
        redundant_queries=int(team.redundant_queries),
        robot_queries=tuple(int(n) for n in team.robot_queries),
    )


def header_version(robots: int) -> int:
    """The trace version an episode of `robots` robots is written as (`records`)."""
    return SINGLE_TRACE_VERSION if robots == 1 else TRACE_VERSION
