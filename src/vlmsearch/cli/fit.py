"""`vlmsearch study fit`: rerun the fit of the `paper` preset to the paper's baselines.

Formerly `fit-preset` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_out_dir, check_workers, seed_option
from vlmsearch.cli.client import (
    BACKEND_OPTION,
    BASE_URL_OPTION,
    CAPABILITIES_OPTION,
    CONCURRENCY_OPTION,
    MODEL_OPTION,
    SAVE_TRACES_OPTION,
    YES_OPTION,
    client_limits,
    study_backend,
)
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
    executor: str = typer.Option("local", help="local (process pool), serial, or ray."),
    concurrency: int = CONCURRENCY_OPTION,
    save_traces: bool = SAVE_TRACES_OPTION,
    backend: str | None = BACKEND_OPTION,
    model: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
) -> None:
    """Fit the free parameters to Random's and Coverage's convergence and the VLM accuracy.

    Runs the documented grid (vlmsearch.study.fit.FIT_GRID) over the fixed choices
    (FIT_FIXED) as a sweep of the two baselines plus a Direct-Score interface study per
    cell, and writes OUT/fit.csv ranked by the objective (docs/fit.md).
    """
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.fit import run_fit

    # the VLM flags are aliases of backend.* (options.FLAG_KEYS); run_fit's sweep and
    # interface studies build their VLM from the preset's backend section
    base = effective_preset(
        preset, sets, backend=backend, model=model, base_url=base_url, capabilities=capabilities
    )
    b = base.backend
    limits = client_limits(b.kind, concurrency, None, None, b.capabilities)
    make_executor(executor, workers=workers, concurrency=concurrency)
    check_workers(workers)
    check_out_dir(out)
    study_backend(base, yes, "the fit")  # checked, and a remote VLM asks first
    table = run_fit(out, base=base, trials=trials, interface_targets=interface_targets,
                    seed=seed, workers=workers, progress=progress, executor=executor,
                    concurrency=limits.concurrency, save_traces=save_traces,
                    on_stage=lambda line: typer.echo(line, err=True))  # fmt: skip
    cols = ["cell", "random_converged_pp", "coverage_converged_pp", "interface_accuracy_pp",
            "objective_pp2"]  # fmt: skip
    typer.echo(table[cols].to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    typer.echo(f"best: {table['cell'].iloc[0]}; wrote {out}/fit.csv")
