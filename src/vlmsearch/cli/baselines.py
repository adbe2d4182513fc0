"""`vlmsearch study baselines`: the field's baselines beside EIG on paired seeds.

Formerly `baseline-study` (a hidden alias).
"""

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
    YES_OPTION,
    client_limits,
    study_backend,
)
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset

__all__ = ["baseline_study"]


commands = command_app()


@commands.command("baselines")
def baseline_study(
    preset: str = typer.Option("paper", help="Preset name (paper, quick, ...)."),
    trials: int = typer.Option(
        40, min=1, help="Trials of Random, Coverage, Frontier, Greedy, EIG."
    ),
    pouct_trials: int = typer.Option(20, min=1, help="Trials of POUCT at 10 and 100 ms."),
    pouct_slow_trials: int = typer.Option(
        8, min=1, help="Trials of POUCT at 1000 ms and at 300 simulations per step."
    ),
    pouct: bool = typer.Option(
        True, help="Include POUCT (needs the optional extra 'pomdp'; skipped with a note if not)."
    ),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every condition."),
    calibration: Path | None = typer.Option(
        None, help="Calibration JSON (e.g. reproduce's calibration.json; default: none)."
    ),
    out: Path = typer.Option(
        Path("results/baselines"), "--out", "-o", help="Output folder (resumable)."
    ),
    executor: str = typer.Option("local", help="local (process pool), serial, or ray."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    concurrency: int = CONCURRENCY_OPTION,
    save_traces: bool = SAVE_TRACES_OPTION,
    sets: list[str] | None = SET_OPTION,
    backend: str | None = BACKEND_OPTION,
    model_name: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
) -> None:
    """Run (or resume) the side-by-side study of docs/baselines.md; write baselines.csv/.png.

    Each group (field, pouct, pouct-1s) is a search study in its own sub-folder of OUT.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.cli.search import backend_spec
    from vlmsearch.planning.pouct import MISSING, pomdp_available
    from vlmsearch.study.baselines import default_groups, run_baseline_study, table_lines
    from vlmsearch.study.executors import make_executor

    p = effective_preset(
        preset,
        sets,
        backend=backend,
        model=model_name,
        base_url=base_url,
        capabilities=capabilities,
    )
    with_pouct = pouct and pomdp_available()
    if pouct and not with_pouct:
        typer.echo(f"POUCT skipped: {MISSING}", err=True)
    groups = default_groups(trials, pouct_trials, pouct_slow_trials, pouct=with_pouct)
    for g in groups:
        g.conditions()  # every spec checked before any file is written
    check_seed_range(seed, max(g.trials for g in groups))
    limits = client_limits(p.backend.kind, concurrency, None, None, p.backend.capabilities)
    make_executor(executor, workers=workers, concurrency=concurrency)
    check_workers(workers)
    check_out_dir(out)
    spec = study_backend(p, yes, "the baseline study") or backend_spec(p, None, False)
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, p.search.interface, p.world.vocabulary).to_dict()
    )
    res = run_baseline_study(
        p, out, groups, seed=seed, backend=spec, calibration=model,
        calibration_path=None if calibration is None else str(calibration), executor=executor,
        workers=workers, progress=progress, concurrency=limits.concurrency,
        save_traces=save_traces,
    )  # fmt: skip
    typer.echo("\n".join(table_lines(res.table)))
    typer.echo(f"wrote {out}/baselines.csv, baselines.png")
