"""The team viewer's layout of a team trace (``vlmsearch-team-trace``, before version 3).

Team episodes were once written in an unversioned layout of their own: a header (preset,
seed, planner, starts, scenario, result) and per step every robot's cell, path and queried
cells, the shown belief's occupancy, entropies and posterior, and the team's queries so
far. A team trace is now a versioned trace (`vlmsearch.records`, version 3, the robots
dimension); `team_view` turns one into that layout, which the team viewer and GIF draw and
older files still have (they load as before). An episode on a map keeps the header's
``map`` (the floor plan) in this layout too.
"""

from __future__ import annotations

from typing import Any

from vlmsearch.records import RobotRecord, StepRecord, Trace, TraceError

__all__ = ["TEAM_FORMAT", "team_view"]

#: The format tag of the unversioned team layout.
TEAM_FORMAT = "vlmsearch-team-trace"


def _step(s: StepRecord, k: int, asked: int) -> dict[str, Any]:
    robots = s.robots or (RobotRecord(s.position, s.detections, s.path, s.move),)
    if len(robots) != k:
        raise TraceError(f"step {s.step}: not one robot record per robot ({k} robots)")
    return {
        "step": s.step,
        "positions": [list(r.position) for r in robots],
        "paths": [None if r.path is None else [list(c) for c in r.path] for r in robots],
        "queries": [[list(q.cell) for q in s.queries if (q.robot or 0) == i] for i in range(k)],
        "occupancy": s.occupancy,
        "H_sp": s.H_sp,
        "H_sem": s.H_sem,
        "posterior": [[list(c), p] for c, p in s.posterior.candidates],
        "pi_empty": s.posterior.undiscovered,
        "vlm_queries": asked,
    }


def team_view(trace: Trace) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(header, steps) of a versioned trace in the team viewer's layout (a one-robot
    trace is a team of one)."""
    h = trace.header
    starts = (h.team or {}).get("starts")
    if starts is None:
        starts = [list(trace.steps[0].position)]
    header = {
        "format": TEAM_FORMAT,
        "preset": h.preset,
        "seed": h.seed,
        "planner": h.planner,
        "starts": starts,
        "scenario": h.scenario,
        "result": h.result or {},
    }
    if h.map is not None:  # the floor plan (`records._map`); the open grid has none
        header["map"] = h.map
    steps, asked = [], 0
    for s in trace.steps:
        asked += len(s.queries)
        steps.append(_step(s, h.robots, asked))
    return header, steps
