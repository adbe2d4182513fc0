"""`vlmsearch study sweep`: a grid of preset overrides × search conditions on paired seeds."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_out_dir, check_seed_range, check_workers, seed_option
from vlmsearch.cli.client import (
    BACKEND_OPTION,
    BASE_URL_OPTION,
    CAPABILITIES_OPTION,
    CONCURRENCY_OPTION,
    MODEL_OPTION,
    SAVE_TRACES_OPTION,
    client_limits,
    study_backend,
)
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset

__all__ = ["sweep"]


commands = command_app()


@commands.command("sweep")
def sweep(
    preset: str = typer.Option("paper", help="Base preset (paper, quick, ...)."),
    grid: list[str] = typer.Option(
        [], "--grid", help="KEY=V1,V2,... over a preset field (repeatable), e.g. sensor.radius=0,1."
    ),
    sets: list[str] | None = SET_OPTION,
    conditions: str = typer.Option(
        "random,coverage,eig:alpha=0.5:beta=0.5",
        help="Comma list of planner specs (see `vlmsearch list planners`); 'paper' = the seven.",
    ),
    trials: int | None = typer.Option(None, min=1, help="Trials per cell and condition."),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i everywhere."),
    out: Path = typer.Option(
        Path("results/sweep"), "--out", "-o", help="Output folder (resumable)."
    ),
    interface: str | None = typer.Option(None, help="Elicitation interface (default: preset)."),
    calibrate: bool = typer.Option(
        True, help="Calibrate each cell on its own setting first (as reproduce does)."
    ),
    calibration_targets: int = typer.Option(500, min=50, help="Calibration targets per cell."),
    executor: str = typer.Option("local", help="local (process pool), serial, or ray."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    address: str | None = typer.Option(None, help="Ray cluster address (default: start local)."),
    yes: bool = typer.Option(
        False,
        "--yes",
        "-y",
        help="Run more than 10 000 trials or 100 per-cell calibrations; send paid requests.",
    ),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    concurrency: int = CONCURRENCY_OPTION,
    save_traces: bool = SAVE_TRACES_OPTION,
    backend: str | None = BACKEND_OPTION,
    model: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
) -> None:
    """Run (or resume) a sweep; write trials.csv, cells.csv and one heatmap per metric."""
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.store import check_study_kind
    from vlmsearch.study.sweep import parse_grid, run_sweep
    from vlmsearch.vlm.interfaces import get_interface

    # --trials and --interface stay arguments here, not preset fields (`options.FLAG_KEYS`)
    base = effective_preset(
        preset, sets, backend=backend, model=model, base_url=base_url, capabilities=capabilities
    )
    axes = parse_grid(grid)
    conds = parse_conditions(conditions)
    iface = interface or base.search.interface
    get_interface(iface)
    check_seed_range(seed, trials or base.trials)
    make_executor(executor, workers=workers, address=address, concurrency=concurrency)
    limits = client_limits(base.backend.kind, concurrency, None, None, base.backend.capabilities)
    check_workers(workers)
    check_out_dir(out)
    check_study_kind(out, "sweep")
    spec = study_backend(base, yes, "the sweep", with_vlm=False)
    res = run_sweep(
        base,
        axes,
        conds,
        out,
        trials=trials,
        seed=seed,
        interface=iface,
        backend=spec,
        calibrate=calibrate,
        calibration_targets=calibration_targets,
        executor=executor,
        workers=workers,
        address=address,
        yes=yes,
        progress=progress,
        concurrency=limits.concurrency,
        save_traces=save_traces,
        on_stage=lambda line: typer.echo(line, err=True),
    )
    show = ["cell", "label", "n", "converged", "correct", "accuracy_among_converged"]
    if len(res.cells):
        typer.echo(res.cells[show].to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    typer.echo(
        f"{'resumed; ' if res.resumed else ''}{res.n_new} new trials in {res.wall_s:.1f} s; "
        f"wrote {out}/cells.csv, trials.csv, heatmap_*.png"
    )
