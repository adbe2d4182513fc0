"""`vlmsearch count-study`: true candidate count × what the agent is told about it."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli import app
from vlmsearch.cli.checks import check_out_dir, check_seed_range, check_workers, seed_option
from vlmsearch.cli.options import SET_OPTION, effective_preset

__all__ = ["count_study"]


@app.command("count-study")
def count_study(
    preset: str = typer.Option("paper", help="Base preset (paper, quick, ...)."),
    sets: list[str] | None = SET_OPTION,
    truths: str = typer.Option("6,10,14", help="Comma list of true candidate counts N."),
    modes: str = typer.Option(
        "known,assumed:10,unknown",
        help="Comma list of search.candidate_count modes (known, assumed:K, unknown).",
    ),
    condition: str = typer.Option("eig:alpha=0.5:beta=0.5", help="Planner spec."),
    trials: int | None = typer.Option(None, min=1, help="Trials per cell (default: preset)."),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every cell."),
    out: Path = typer.Option(
        Path("results/count_study"), "--out", "-o", help="Output folder (resumable)."
    ),
    calibration_targets: int = typer.Option(500, min=50, help="Calibration targets (once)."),
    executor: str = typer.Option("local", help="local (process pool) or serial."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Run (or resume) the candidate-count study; write report.md and count_study.png."""
    from vlmsearch.cli import fail
    from vlmsearch.config import parse_candidate_count
    from vlmsearch.study.count_study import count_axes, run_count_study
    from vlmsearch.study.engine import cell_preset
    from vlmsearch.study.store import check_study_kind
    from vlmsearch.study.sweep import grid_cells

    base = effective_preset(preset, sets)
    try:
        ns = [int(v) for v in truths.split(",") if v.strip()]
    except ValueError:
        fail(f"--truths {truths!r}: write a comma list of integers, e.g. 6,10,14")
    ms = [m.strip() for m in modes.split(",") if m.strip()]
    for m in ms:
        parse_candidate_count(m)
    for c in grid_cells(count_axes(ns, ms)):
        cell_preset(base, c)  # every cell's preset (N >= 1, the prior holds N), checked now
    check_seed_range(seed, trials or base.trials)
    check_workers(workers)
    check_out_dir(out)
    check_study_kind(out, "sweep")
    res = run_count_study(
        base,
        out,
        truths=ns,
        modes=ms,
        condition=condition,
        trials=trials,
        seed=seed,
        calibration_targets=calibration_targets,
        executor=executor,
        workers=workers,
        progress=progress,
        on_stage=lambda line: typer.echo(line, err=True),
    )
    if len(res.cells):
        typer.echo((out / "report.md").read_text(encoding="utf-8"))
    typer.echo(
        f"{'resumed; ' if res.resumed else ''}{res.n_new} new trials in {res.wall_s:.1f} s; "
        f"wrote {out}/report.md, count_study.png, cells.csv, trials.csv"
    )
