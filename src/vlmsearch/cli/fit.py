"""`vlmsearch study fit`: rerun the fit of the `paper` preset to the paper's baselines.

Formerly `fit-preset` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["fit_preset"]


commands = command_app()


@study_command(
    commands, "fit", without={"address", "rpm", "tpm"}, defaults={"preset": "wide-view"},
    helps={"preset": "Base preset the fixed choices and the grid are applied to.",
           "executor": "local (process pool), serial, or ray.",
           "yes": "Run a sweep of more than 10 000 trials (e.g. --trials 50); send paid "
                  "requests."},
)  # fmt: skip
def fit_preset(
    *,
    out: Path = typer.Option(Path("results/fit"), "--out", "-o", help="Output folder (resumable)."),
    trials: int | None = trials_option("Paired trials per cell and baseline (default 40)."),
    interface_targets: int = typer.Option(500, min=50, help="Interface-study targets per cell."),
    query_grid: str = typer.Option(
        "default",
        "--query-grid",
        help="The query policy's values, search.query_policy=V1,V2,... (fitted on the paper's "
        "Spatial-EIG queries, 16.2); 'default' is FIT_QUERY_GRID, 'none' leaves the "
        "policy out of the fit (the base preset's, no Spatial-EIG runs).",
    ),
    seed: int = seed_option(0, "Base seed."),
    opts: StudyOptions,
) -> None:
    """Fit the free parameters to Random's and Coverage's convergence and the VLM accuracy.

    Runs the documented grid (vlmsearch.study.fit.FIT_GRID) over the fixed choices
    (FIT_FIXED) as a sweep of the two baselines plus a Direct-Score interface study per
    cell, each cell once per query policy (FIT_QUERY_GRID) with Spatial-EIG beside them;
    the policy is fitted on Spatial-EIG's query count only. Writes OUT/fit.csv ranked by
    the objective and OUT/queries.csv (docs/fit.md).
    """
    from vlmsearch.study.fit import FIT_QUERY_GRID, run_fit

    qgrid = {"default": FIT_QUERY_GRID, "none": None}.get(query_grid.strip().lower(), query_grid)

    # the VLM flags are aliases of backend.* (options.FLAG_KEYS); run_fit's sweep and
    # interface studies build their VLM from the preset's backend section
    base = opts.effective(trials=trials, default_trials=40)
    ready = opts.prepare(base, "the fit", out=out)  # a remote VLM asks first
    table = run_fit(out, base=base, trials=base.trials, interface_targets=interface_targets,
                    query_grid=qgrid, seed=seed, yes=opts.yes,
                    on_stage=lambda line: typer.echo(line, err=True),
                    **opts.engine(ready.limits))  # fmt: skip
    cols = ["cell", *(["query_policy", "spatial_eig_queries"] if qgrid else []),
            "random_converged_pp", "coverage_converged_pp", "interface_accuracy_pp",
            "objective_pp2"]  # fmt: skip
    typer.echo(table[cols].to_string(index=False, float_format=lambda x: f"{x:.1f}"))
    typer.echo(f"best: {table['cell'].iloc[0]}; wrote {out}/fit.csv")
