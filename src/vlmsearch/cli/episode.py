"""Episode command: `episode` — run one seeded search-and-identify episode and report it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import check_out_file, number, seed_option
from vlmsearch.cli.client import (
    BACKEND_OPTION,
    BASE_URL_OPTION,
    CAPABILITIES_OPTION,
    MODEL_OPTION,
    YES_OPTION,
    confirm_remote,
)
from vlmsearch.cli.describe import LENIENT_HELP, VOCABULARY_HELP, read_description
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset, same_as
from vlmsearch.cli.replay import (
    FPS_HELP,
    MAX_FRAMES_HELP,
    STRIDE_HELP,
    check_outputs,
    write_outputs,
)
from vlmsearch.config import PlannerConfig
from vlmsearch.registry import format_spec

commands = command_app()


#: Fields `--json` always prints (the library result has a few more).
SUMMARY_FIELDS = (
    "converged",
    "correct",
    "steps",
    "declared_id",
    "target_id",
    "candidates_discovered",
    "target_seen",
    "vlm_queries",
    "failed_queries",
    "plan_ms_median",
    "plan_ms_max",
)


@commands.command("episode")
def episode(
    preset: str = typer.Option("paper", help="Preset name (paper, quick)."),
    planner: str | None = typer.Option(
        None,
        help="Planner spec NAME or NAME:key=value:... (eig, random, coverage, plugins: "
        "see `vlmsearch list planners`; default: the preset's, eig). " + same_as("--planner"),
    ),
    alpha: float | None = typer.Option(
        None, callback=number(0.0), help="EIG spatial weight >= 0 (default 0.5)."
    ),
    beta: float | None = typer.Option(
        None, callback=number(0.0), help="EIG semantic weight >= 0 (default 0.5)."
    ),
    horizon: int | None = typer.Option(
        None, min=1, max=10, help="Planning horizon (default: preset). " + same_as("--horizon")
    ),
    seed: int = seed_option(0, "Episode seed (environment, sensor, images)."),
    interface: str | None = typer.Option(
        None, help="Elicitation interface (default: preset). " + same_as("--interface")
    ),
    calibration: Path | None = typer.Option(
        None, help="Calibration JSON (or a saved observation model); default: parametric model."
    ),
    trace: Path | None = typer.Option(
        None, help="Write a JSON-lines replay trace here (.jsonl, what `replay` reads)."
    ),
    replay: Path | None = typer.Option(
        None, help="Write a self-contained HTML replay viewer here (.html)."
    ),
    gif: Path | None = typer.Option(None, help="Write the replay as an animated GIF (.gif)."),
    mp4: Path | None = typer.Option(None, help="Write the replay as MP4 (.mp4; needs PyAV)."),
    frame_stride: int | None = typer.Option(None, "--frame-stride", min=1, help=STRIDE_HELP),
    max_frames: int = typer.Option(150, min=2, max=2000, help=MAX_FRAMES_HELP),
    fps: float = typer.Option(5.0, callback=number(0.1, 60.0), help=FPS_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
    description: str | None = typer.Option(
        None,
        help='Target description, free-form ("the crimson stripy three-sided thing"). '
        + same_as("--description"),
    ),
    vocabulary: str | None = typer.Option(
        None, help=f"{VOCABULARY_HELP} Default: preset's. {same_as('--vocabulary')}"
    ),
    lenient: bool = typer.Option(False, help=LENIENT_HELP),
    backend: str | None = BACKEND_OPTION,
    vlm_model: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
    sets: list[str] | None = SET_OPTION,
) -> None:
    """Run one episode: move, sense, query the VLM, fuse, until max π >= η or T_max.

    The embedded VLM takes the preset's `vlm` section; a trace records the effective preset.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.episode import run_episode, write_trace
    from vlmsearch.planning import PLANNERS, get_params, make_planner
    from vlmsearch.planning.base import parse_planner

    if description is not None:
        vocab = vocabulary or effective_preset(preset, sets, world=False).world.vocabulary
        description = read_description(description, vocab, lenient)
    # --vocabulary, --description, --horizon, --interface, --planner and the VLM flags:
    # aliases of their --set keys
    p = effective_preset(
        preset,
        sets,
        vocabulary=vocabulary,
        description=description,
        horizon=horizon,
        interface=interface,
        planner=planner,
        backend=backend,
        model=vlm_model,
        base_url=base_url,
        capabilities=capabilities,
    )
    # unknown: one line listing the registered planners
    name, params = parse_planner(p.planner.spec)
    known = PLANNERS.parameters(name)
    for key, value in (("alpha", alpha), ("beta", beta)):
        if value is None:
            continue
        if key not in known:  # it would change nothing: say so
            fail(
                f"--{key} does not apply to the {name!r} planner (its parameters: "
                f"{', '.join(known) or 'none'})"
            )
        params[key] = value
    full = get_params(make_planner(name, **params))  # validates the combination
    if (alpha, beta) != (None, None):  # the preset records what runs
        p = dataclasses.replace(p, planner=PlannerConfig(format_spec(name, params)))
    planner = name
    iface = p.search.interface  # checked by effective_preset
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, iface, p.world.vocabulary)
    )
    check_outputs(replay, gif, mp4)
    # before the episode runs: `replay` reads .jsonl only, and a folder or an unwritable
    # place would fail only after all the work
    from vlmsearch.records import TRACE_SUFFIXES

    check_out_file(trace, "--trace", TRACE_SUFFIXES)
    wants_replay = replay is not None or gif is not None or mp4 is not None
    confirm_remote(p, yes, "the episode")
    if p.team.robots > 1:  # a team of robots (docs/team.md)
        from vlmsearch.cli.team import team_episode

        if mp4 is not None:
            fail("--mp4 is not available for a team episode (use --replay or --gif)")
        team_episode(p, planner, params, seed, iface, model, trace, replay, gif, fps, as_json)
        return
    result = run_episode(  # the preset's VLM (`build_vlm`), as the library runs it
        p,
        planner,
        params,
        seed,
        interface=iface,
        observation_model=model,
        record_trace=trace is not None or wants_replay,
    )
    if trace is not None:
        write_trace(result, trace)
    written = []
    if wants_replay:
        from vlmsearch.replay import replay_from_result

        written = write_outputs(
            replay_from_result(result),
            html=replay,
            gif=gif,
            mp4=mp4,
            stride=frame_stride,
            max_frames=max_frames,
            fps=fps,
        )
    if as_json:
        d = result.to_dict()
        out = {k: d[k] for k in SUMMARY_FIELDS}
        out.update({k: v for k, v in d.items() if k not in out})
        typer.echo(json.dumps(out))
        return
    cond = (
        f"eig(α={full['alpha']:g}, β={full['beta']:g})"
        if planner == "eig"
        else format_spec(planner, params)
    )
    if result.converged:
        verdict = "correct" if result.correct else f"wrong (target is candidate {result.target_id})"
        head = (
            f"converged after {result.steps} steps: declared candidate {result.declared_id} at "
            f"{tuple(result.declared_cell or ())} with π = {result.declared_probability:.3f} — "
            f"{verdict}"
        )
    else:
        seen = "seen" if result.target_seen else "never seen"
        head = (
            f"not converged after {result.steps} steps (best π = "
            f"{result.declared_probability:.3f}; target {seen})"
        )
    typer.echo(f"{preset} seed {seed}, {cond}, {result.interface}: {head}")
    typer.echo(
        f"discovered {result.candidates_discovered}/{p.world.n_candidates} candidates, "
        f"{result.vlm_queries} VLM queries ({result.failed_queries} failed); planning "
        f"median {result.plan_ms_median:.2f} ms, max {result.plan_ms_max:.2f} ms"
    )
    if p.world.map is not None:  # positions in metres: the map's resolution is kept
        from vlmsearch.world.layout import world_layout

        plan = world_layout(p).plan
        w, h = plan.shape
        where = ""
        if result.declared_cell is not None:
            mx, my = plan.to_metres(result.declared_cell)
            what = "declared" if result.converged else "best candidate at"
            where = f"; {what} cell {tuple(result.declared_cell)} = ({mx:.2f} m, {my:.2f} m)"
        typer.echo(
            f"map {plan.name}: {w}x{h} cells of {plan.resolution:g} m, {plan.n_free} free{where}"
        )
    if trace is not None:
        typer.echo(f"wrote trace {trace}")
    for path in written:
        typer.echo(f"wrote {path}")
