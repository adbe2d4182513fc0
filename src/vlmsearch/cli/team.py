"""Teams of robots: `episode` with ``--set team.robots=K`` (K > 1), and `vlmsearch study team`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app
from vlmsearch.config import Preset

commands = command_app()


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
    from vlmsearch.episode import episode_trace, run_episode, write_trace
    from vlmsearch.records.team_view import team_view
    from vlmsearch.replay.team import write_team_gif, write_team_html
    from vlmsearch.study.backends import BackendSpec, build_backend

    wants = trace is not None or replay is not None or gif is not None
    r = run_episode(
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
    if wants:
        header, steps = team_view(episode_trace(r))  # the team viewer's layout
        if trace is not None:
            written.append(write_trace(r, trace))
        if replay is not None:
            written.append(write_team_html(header, steps, replay))
        if gif is not None:
            written.append(write_team_gif(header, steps, gif, fps=fps))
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


def _ints(text: str, flag: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        fail(f"{flag} {text!r}: write integers separated by commas (e.g. 1,2,3,4)")
    if not vals or min(vals) < 1:
        fail(f"{flag} {text!r}: every K must be >= 1")
    return vals


@study_command(commands, "team", without={"rpm", "tpm", "progress"})
def team_study(
    *,
    robots: str = typer.Option("1,2,3,4", help="Team sizes K, comma-separated."),
    sharing: str = typer.Option("full,none,periodic:5", help="Sharing modes, comma-separated."),
    planning: str = typer.Option("coordinated,independent", help="Planning modes."),
    conditions: str = typer.Option(
        "eig",
        help="Planner specs (comma list) each run in every team condition; default eig "
        "(claim-aware EIG for a team; see `vlmsearch list planners`).",
    ),
    trials: int | None = trials_option("Paired trials per condition (default 20): seeds S..S+N-1."),
    seed: int = seed_option(0, "Base seed S; trial i uses seed S + i in every condition."),
    seeds: int | None = typer.Option(None, "--seeds", min=1, hidden=True),  # --trials N --seed 0
    out: Path = typer.Option(Path("results/team"), "--out", "-o", help="Output folder."),
    opts: StudyOptions,
) -> None:
    """Team study: K robots × sharing × planning on paired seeds (docs/team.md)."""
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.team_study import run_team_study, team_conditions

    if seeds is not None:  # the old spelling: seeds 0..N-1
        if (trials is not None and trials != seeds) or seed != 0:
            fail("--seeds N is --trials N --seed 0: give --trials and --seed instead")
        trials = seeds
    p = opts.effective(trials=trials, default_trials=20)
    n = p.trials
    check_seed_range(seed, n)
    ks = _ints(robots, "--robots")
    shs = [s.strip() for s in sharing.split(",") if s.strip()]
    pls = [s.strip() for s in planning.split(",") if s.strip()]
    conds = team_conditions(ks, shs, pls)  # bad specs: one line, before anything is written
    planners = parse_conditions(conditions)
    for k in ks:
        p.with_overrides(team={"robots": k})
    ready = opts.prepare(p, "the team study", out=out)
    typer.echo(f"{len(conds) * len(planners)} conditions x {n} seeds on {p.name}")
    run_team_study(
        p, out, robots=ks, sharings=shs, plannings=pls, seeds=tuple(range(seed, seed + n)),
        conditions=planners,
        backend=ready.backend, progress=lambda c: typer.echo(f"done {c.label}"),
        **opts.engine(ready.limits),
    )  # fmt: skip
    typer.echo(f"wrote {out}/trials.csv, summary.csv, paired.csv, team_study.png")


def replay_team(
    trace: Path, html: Path | None, gif: Path | None, mp4: Path | None, fps: float
) -> None:
    """`vlmsearch replay` of a team trace: the team viewer and/or GIF."""
    from vlmsearch.replay.team import write_team_gif, write_team_html
    from vlmsearch.replay.team_checks import read_team_trace

    if mp4 is not None:
        fail("--mp4 is not available for a team trace (use --html or --gif)")
    header, steps = read_team_trace(trace)
    if html is not None:
        typer.echo(f"wrote {write_team_html(header, steps, html)}")
    if gif is not None:
        typer.echo(f"wrote {write_team_gif(header, steps, gif, fps=fps)}")
