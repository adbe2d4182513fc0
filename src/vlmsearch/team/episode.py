"""One team episode: the loop over `TeamSearchEnv` and `TeamAgent`, and its outcome.

    obs = env.reset(seed)                  # every robot senses from its start cell
    loop: actions = team.act(obs)          # fuse (sharing mode), then declare or plan all
          record the step (optional)
          Declare -> stop;  moves -> obs = env.step(actions)   (simultaneous, no collisions)
          after T_max team steps the env truncates: the robots fuse the last views, stop

A one-robot team (``team.robots = 1``) runs `episode.run_episode`, today's single-robot
loop, unless ``force_team`` (used by the tests to show the team loop matches it).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch import episode as single
from vlmsearch.agent import Perception
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import Preset
from vlmsearch.env.team import TeamSearchEnv, robot_name
from vlmsearch.planning.base import make_planner
from vlmsearch.planning.coordinated import ClaimAwareEIG
from vlmsearch.records import encode_occupancy
from vlmsearch.team.agent import TeamAgent
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.world.actions import Declare

__all__ = ["TEAM_TRACE_FORMAT", "TeamEpisodeResult", "run_team_episode", "write_team_trace"]

TEAM_TRACE_FORMAT = "vlmsearch-team-trace"


@dataclass(frozen=True)
class TeamEpisodeResult:
    """Outcome of one team episode (`declared_id`/`target_id`: world ids, evaluation only).

    `steps` are team steps (every robot moves once per step); `robot_steps` = K · steps;
    `redundant_queries` counts queries about a candidate another robot's belief had
    already ruled out (π < 0.01; always 0 under full sharing: one belief).
    """

    robots: int
    sharing: str
    planning: str
    converged: bool
    correct: bool
    steps: int
    robot_steps: int
    declared_id: int | None
    target_id: int
    declared_cell: tuple[int, int] | None
    declared_probability: float
    declared_by: int | None
    candidates_discovered: int
    target_seen: bool
    vlm_queries: int
    failed_queries: int
    redundant_queries: int
    plan_ms_median: float
    plan_ms_max: float
    seed: int
    planner: str
    trace: tuple[dict[str, Any], ...] | None = None
    header: dict[str, Any] | None = field(default=None)

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k not in ("trace", "header")}
        d["declared_cell"] = None if self.declared_cell is None else list(self.declared_cell)
        return d


def _step_record(env: TeamSearchEnv, team: TeamAgent) -> dict[str, Any]:
    b = team.brains[team.declared_by or 0]
    ids, pi, pi0 = b.posterior()
    return {
        "step": int(env.steps),
        "positions": [list(c) for c in team.positions],
        "paths": [None if p is None else [list(c) for c in p.path] for p in team.last_plans],
        "queries": [[list(a.cell) for a in ans] for ans in team.last_answers],
        "occupancy": encode_occupancy(b.spatial.probabilities),
        "H_sp": float(b.spatial.entropy()),
        "H_sem": float(b.semantic.entropy()),
        "posterior": [[list(c), float(p)] for c, p in zip(ids, pi, strict=True)],
        "pi_empty": float(pi0),
        "vlm_queries": int(team.vlm_queries),
    }


def run_team_episode(
    preset: Preset,
    planner_name: str = "eig",
    planner_params: dict[str, Any] | None = None,
    seed: int = 0,
    *,
    backend: Any = None,
    interface: Any = None,
    observation_model: SemanticObservationModel | None = None,
    record_trace: bool = False,
    force_team: bool = False,
) -> TeamEpisodeResult:
    """Run one seeded team episode (``preset.team``); see the module docstring."""
    params = dict(planner_params or {})
    team_cfg = preset.team
    if team_cfg.robots == 1 and not force_team:
        r = single.run_episode(
            preset,
            planner_name,
            params,
            seed,
            backend=backend,
            interface=interface,
            observation_model=observation_model,
        )
        return TeamEpisodeResult(
            1, team_cfg.sharing, team_cfg.planning, r.converged, r.correct, r.steps, r.steps,
            r.declared_id, r.target_id, r.declared_cell, r.declared_probability,
            0 if r.converged else None, r.candidates_discovered, r.target_seen,
            r.vlm_queries, r.failed_queries, 0, r.plan_ms_median, r.plan_ms_max, seed,
            planner_name,
        )  # fmt: skip
    env = TeamSearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    tasks = [env.task(i) for i in range(env.n_robots)]
    model = observation_model or single._default_model(tasks[0].vocabulary.name)
    model.check_vocabulary(tasks[0].vocabulary)
    iface = get_interface(interface if interface is not None else preset.search.interface)
    be = backend if backend is not None else single.default_backend(preset.vlm, preset.backend)
    queries = attribute_queries(tasks[0].vocabulary)

    def planner() -> Any:
        if planner_name == "eig":
            return ClaimAwareEIG(**params)
        return make_planner(planner_name, **params)

    team = TeamAgent(
        tasks,
        [planner() for _ in tasks],
        team=team_cfg,
        sensor=preset.sensor,
        search=preset.search,
        observation_model=model,
        perception=lambda: Perception(be, iface, queries),
        rng=env.world.planner_rng(),
        blur=preset.blur,
    )
    steps: list[dict[str, Any]] = []
    while True:
        actions = team.act(obs)
        if record_trace:
            steps.append(_step_record(env, team))
        if isinstance(actions[robot_name(0)], Declare):
            env.step(actions)
            break
        obs, _, _, trunc, _ = env.step(actions)
        if trunc[robot_name(0)]:
            team.finish(obs)
            if record_trace:
                steps.append(_step_record(env, team))
            break
    world = env.world
    cell, prob = team.declaration()
    converged = team.declared_by is not None or team.confident_robot() is not None
    declared_id = world.candidate_id(cell)
    ms = np.asarray(team.plan_ms) if team.plan_ms else np.zeros(1)
    header = None
    if record_trace:
        header = {
            "format": TEAM_TRACE_FORMAT,
            "preset": preset.to_dict(),
            "seed": int(seed),
            "planner": planner_name,
            "starts": [list(c) for c in env.starts],
            "scenario": world.scenario.to_dict(),
        }
    return TeamEpisodeResult(
        robots=env.n_robots,
        sharing=team_cfg.sharing,
        planning=team_cfg.planning,
        converged=bool(converged),
        correct=bool(converged and declared_id == world.scenario.target_id),
        steps=int(team.steps),
        robot_steps=int(team.steps * env.n_robots),
        declared_id=declared_id,
        target_id=int(world.scenario.target_id),
        declared_cell=cell,
        declared_probability=float(prob),
        declared_by=team.declared_by,
        candidates_discovered=max(b.semantic.n_discovered for b in team.brains),
        target_seen=bool(env.target_seen),
        vlm_queries=int(team.vlm_queries),
        failed_queries=int(team.failed_queries),
        redundant_queries=int(team.redundant_queries),
        plan_ms_median=float(np.median(ms)),
        plan_ms_max=float(ms.max()),
        seed=int(seed),
        planner=planner_name,
        trace=tuple(steps) if record_trace else None,
        header=header,
    )


def write_team_trace(result: TeamEpisodeResult, path: Path | str) -> Path:
    """JSON Lines: the header (preset, starts, scenario, result), then one line per step."""
    if result.trace is None or result.header is None:
        raise ValueError("this team episode was run without record_trace=True")
    out = Path(path)
    lines = [json.dumps({**result.header, "result": result.to_dict()})]
    lines += [json.dumps(s) for s in result.trace]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
