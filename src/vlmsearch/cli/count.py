"""`vlmsearch study count`: true candidate count × what the agent is told about it.

Formerly `count-study` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["count_study"]

_DEFAULT_CONDITION = "eig:alpha=0.5:beta=0.5"


commands = command_app()


@study_command(commands, "count", without={"address", "rpm", "tpm"})
def count_study(
    *,
    truths: str = typer.Option("6,10,14", help="Comma list of true candidate counts N."),
    modes: str = typer.Option(
        "known,assumed:10,unknown",
        help="Comma list of search.candidate_count modes (known, assumed:K, unknown).",
    ),
    conditions: str = typer.Option(
        _DEFAULT_CONDITION,
        "--conditions",
        help="Planner spec (one: the study varies the count, not the planner).",
    ),
    condition: str | None = typer.Option(None, "--condition", hidden=True),  # the old spelling
    trials: int | None = trials_option("Trials per cell (default: the preset's)."),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every cell."),
    out: Path = typer.Option(
        Path("results/count_study"), "--out", "-o", help="Output folder (resumable)."
    ),
    calibration_targets: int = typer.Option(500, min=50, help="Calibration targets (once)."),
    opts: StudyOptions,
) -> None:
    """Run (or resume) the candidate-count study; write report.md and count_study.png."""
    from vlmsearch.cli import fail
    from vlmsearch.config import parse_candidate_count
    from vlmsearch.study.count_study import count_axes, run_count_study
    from vlmsearch.study.engine import cell_preset
    from vlmsearch.study.sweep import grid_cells

    base = opts.effective(trials=trials)
    if condition is not None and conditions not in (condition, _DEFAULT_CONDITION):
        fail("give the planner once, with --conditions")
    spec_text = condition if condition is not None else conditions
    if len([c for c in spec_text.split(",") if c.strip()]) != 1:
        fail(f"--conditions {spec_text!r}: the count study takes one planner spec")
    try:
        ns = [int(v) for v in truths.split(",") if v.strip()]
    except ValueError:
        fail(f"--truths {truths!r}: write a comma list of integers, e.g. 6,10,14")
    ms = [m.strip() for m in modes.split(",") if m.strip()]
    for m in ms:
        parse_candidate_count(m)
    for c in grid_cells(count_axes(ns, ms)):
        cell_preset(base, c)  # every cell's preset (N >= 1, the prior holds N), checked now
    check_seed_range(seed, base.trials)
    ready = opts.prepare(base, "the count study", out=out, kind="sweep", with_vlm=False)
    res = run_count_study(
        base,
        out,
        truths=ns,
        modes=ms,
        condition=spec_text.strip(),
        backend=ready.backend,
        trials=base.trials,
        seed=seed,
        calibration_targets=calibration_targets,
        **opts.engine(ready.limits),
        on_stage=lambda line: typer.echo(line, err=True),
    )
    if len(res.cells):
        typer.echo((out / "report.md").read_text(encoding="utf-8"))
    typer.echo(
        f"{'resumed; ' if res.resumed else ''}{res.n_new} new trials in {res.wall_s:.1f} s; "
        f"wrote {out}/report.md, count_study.png, cells.csv, trials.csv"
    )
