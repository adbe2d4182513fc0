"""`episode` with ``--set team.robots=K`` (K > 1): run one team episode and report it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from vlmsearch.config import Preset


def team_episode(
    p: Preset,
    planner: str,
    params: dict[str, Any],
    seed: int,
    interface: str,
    model: Any,
    trace: Path | None,
    replay: Path | None,
    gif: Path | None,
    fps: float,
    as_json: bool,
) -> None:
    """Run the team episode (outputs already checked) and print its summary."""
    from vlmsearch.replay.team import write_team_gif, write_team_html
    from vlmsearch.study.search_study import BackendSpec, build_backend
    from vlmsearch.team.episode import run_team_episode, write_team_trace

    wants = trace is not None or replay is not None or gif is not None
    r = run_team_episode(
        p,
        planner,
        params,
        seed,
        backend=build_backend(BackendSpec().for_preset(p)),
        interface=interface,
        observation_model=model,
        record_trace=wants,
    )
    written = []
    if wants and r.trace is not None and r.header is not None:
        header = {**r.header, "result": r.to_dict()}
        if trace is not None:
            written.append(write_team_trace(r, trace))
        if replay is not None:
            written.append(write_team_html(header, list(r.trace), replay))
        if gif is not None:
            written.append(write_team_gif(header, list(r.trace), gif, fps=fps))
    if as_json:
        typer.echo(json.dumps(r.to_dict()))
        return
    team = p.team
    head = (
        f"converged after {r.steps} team steps ({r.robot_steps} robot-steps): robot "
        f"{r.declared_by} declared candidate {r.declared_id} with π = "
        f"{r.declared_probability:.3f} — {'correct' if r.correct else 'wrong'}"
        if r.converged
        else f"not converged after {r.steps} team steps (best π = {r.declared_probability:.3f})"
    )
    typer.echo(
        f"{p.name} seed {seed}, {team.robots} robots, sharing {team.sharing}, "
        f"{team.planning} planning: {head}"
    )
    typer.echo(
        f"{r.vlm_queries} VLM queries ({r.failed_queries} failed, {r.redundant_queries} about "
        f"candidates another robot had ruled out); planning median {r.plan_ms_median:.2f} ms "
        f"per team step"
    )
    for path in written:
        typer.echo(f"wrote {path}")
