"""Deprecated: `run_team_episode`, the former team loop, now a thin wrapper of the one loop.

`episode.run_episode` runs K = ``preset.team.robots`` robots (docs/team.md) and returns an
`EpisodeResult` whose trace is the versioned format (version 3 for a team). This wrapper
returns the former `TeamEpisodeResult`, with its trace in the former unversioned team
layout (`records.team_view`), for code written against it.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import Preset
from vlmsearch.records import Trace
from vlmsearch.records.team_view import TEAM_FORMAT, team_view

__all__ = [
    "TEAM_TRACE_FORMAT",
    "write_team_trace",
]

TEAM_TRACE_FORMAT = TEAM_FORMAT

_FIELDS = (
    "robots", "sharing", "planning", "converged", "correct", "steps", "robot_steps",
    "declared_id", "target_id", "declared_cell", "declared_probability", "declared_by",
    "candidates_discovered", "target_seen", "vlm_queries", "failed_queries",
    "redundant_queries", "plan_ms_median", "plan_ms_max", "seed", "planner",
)  # fmt: skip


@dataclass(frozen=True)
class TeamEpisodeResult:
    """The former team outcome: `EpisodeResult`'s team fields, the trace as plain dicts."""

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
    header: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in _FIELDS}
        d["declared_cell"] = None if self.declared_cell is None else list(self.declared_cell)
        return d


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
) -> TeamEpisodeResult:
    """Deprecated: `episode.run_episode`, its result in the former team shape."""
    from vlmsearch.episode import run_episode

    warnings.warn(
        "run_team_episode is deprecated: vlmsearch.episode.run_episode runs a team "
        "(preset.team.robots = K)",
        DeprecationWarning,
        stacklevel=2,
    )
    r = run_episode(
        preset,
        planner_name,
        planner_params,
        seed,
        backend=backend,
        interface=interface,
        observation_model=observation_model,
        record_trace=record_trace,
    )
    header = steps = None
    if r.trace is not None and r.header is not None:
        header, view = team_view(Trace(r.header, r.trace))
        header.pop("result")
        steps = tuple(view)
    return TeamEpisodeResult(**{k: getattr(r, k) for k in _FIELDS}, trace=steps, header=header)


def write_team_trace(result: TeamEpisodeResult, path: Path | str) -> Path:
    """Deprecated: the former unversioned team layout (`episode.write_trace` writes one
    versioned trace for any K)."""
    if result.trace is None or result.header is None:
        raise ValueError("this team episode was run without record_trace=True")
    out = Path(path)
    lines = [json.dumps({**result.header, "result": result.to_dict()})]
    lines += [json.dumps(s) for s in result.trace]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
