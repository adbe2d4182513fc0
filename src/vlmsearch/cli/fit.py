"""`vlmsearch study fit`: rerun the fit of the `paper` preset to the paper's baselines.

Formerly `fit-preset` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_out_dir, check_workers, seed_option
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset

__all__ = ["fit_preset"]


commands = command_app()


@commands.command("fit")
def fit_preset(
    out: Path = typer.Option(Path("results/fit"), "--out", "-o", help="Output folder (resumable)."),
    preset: str = typer.Option(
        "wide-view", help="Base preset the fixed choices and the grid are applied to."
    ),
    sets: list[str] | None = SET_OPTION,
    trials: int = typer.Option(40, min=1, help="Paired trials per cell and baseline."),
    interface_targets: int = typer.Option(500, min=50, help="Interface-study targets per cell."),
    seed: int = seed_option(0, "Base seed."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Fit the free parameters to Random's and Coverage's convergence and the VLM accuracy.

    Runs the documented grid (vlmsearch.study.fit.FIT_GRID) over the fixed choices
    (FIT_FIXED) as a sweep of the two baselines plus a Direct-Score interface study per
    cell, and writes OUT/fit.csv ranked by the objective (docs/fit.md).
    """
    from vlmsearch.study.fit import run_fit

    base = effective_preset(preset, sets)
    check_workers(workers)
    check_out_dir(out)
    table = run_fit(out, base=base, trials=trials, interface_targets=interface_targets,
                    seed=seed, workers=workers, progress=progress,
                    on_stage=lambda line: typer.echo(line, err=True))  # fmt: skip
    cols = ["cell", "random_converged_pp", "coverage_converged_pp", "interface_accuracy_pp",
            "objective_pp2"]  # fmt: skip
    typer.echo(table[cols].to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    typer.echo(f"best: {table['cell'].iloc[0]}; wrote {out}/fit.csv")
