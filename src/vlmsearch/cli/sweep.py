"""`vlmsearch study sweep`: a grid of preset overrides × search conditions on paired seeds."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["sweep"]


commands = command_app()


_YES_HELP = "Run more than 10 000 trials or 100 per-cell calibrations; send paid requests."


@study_command(commands, "sweep", without={"rpm", "tpm"}, helps={"yes": _YES_HELP})
def sweep(
    *,
    grid: list[str] = typer.Option(
        [], "--grid", help="KEY=V1,V2,... over a preset field (repeatable), e.g. sensor.radius=0,1."
    ),
    conditions: str = typer.Option(
        "random,coverage,eig:alpha=0.5:beta=0.5",
        help="Comma list of planner specs (see `vlmsearch list planners`); 'paper' = the seven.",
    ),
    trials: int | None = trials_option("Trials per cell and condition (default: the preset's)."),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i everywhere."),
    out: Path = typer.Option(
        Path("results/sweep"), "--out", "-o", help="Output folder (resumable)."
    ),
    interface: str | None = typer.Option(None, help="Elicitation interface (default: preset)."),
    calibrate: bool = typer.Option(
        True, help="Calibrate each cell on its own setting first (as reproduce does)."
    ),
    calibration_targets: int = typer.Option(500, min=50, help="Calibration targets per cell."),
    opts: StudyOptions,
) -> None:
    """Run (or resume) a sweep; write trials.csv, cells.csv and one heatmap per metric."""
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.sweep import parse_grid, run_sweep
    from vlmsearch.vlm.interfaces import get_interface

    base = opts.effective(trials=trials)  # --trials is --set trials (`options.FLAG_KEYS`)
    axes = parse_grid(grid)
    conds = parse_conditions(conditions)
    iface = interface or base.search.interface
    get_interface(iface)
    check_seed_range(seed, base.trials)
    ready = opts.prepare(base, "the sweep", out=out, kind="sweep", with_vlm=False)
    res = run_sweep(
        base,
        axes,
        conds,
        out,
        trials=base.trials,
        seed=seed,
        interface=iface,
        backend=ready.backend,
        calibrate=calibrate,
        calibration_targets=calibration_targets,
        yes=opts.yes,
        **opts.engine(ready.limits),
        on_stage=lambda line: typer.echo(line, err=True),
    )
    show = ["cell", "label", "n", "converged", "correct", "accuracy_among_converged"]
    if len(res.cells):
        typer.echo(res.cells[show].to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    typer.echo(
        f"{'resumed; ' if res.resumed else ''}{res.n_new} new trials in {res.wall_s:.1f} s; "
        f"wrote {out}/cells.csv, trials.csv, heatmap_*.png"
    )
