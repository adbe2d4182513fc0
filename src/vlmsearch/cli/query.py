"""`vlmsearch study query`: query policies (every, selective, budget) x EIG weightings.

Formerly `query-study` (a hidden alias).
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

__all__ = ["query_study"]


commands = command_app()


@commands.command("query")
def query_study(
    preset: str = typer.Option("paper", help="Preset name."),
    sets: list[str] | None = SET_OPTION,
    trials: int = typer.Option(40, min=1, help="Paired trials per weighting and policy."),
    out: Path = typer.Option(
        Path("results/query-study"), "--out", "-o", help="Output folder (resumable)."
    ),
    policies: str | None = typer.Option(
        None,
        help="Comma list of query policy specs (every, selective:tau=T[:discover=true], "
        "budget:k=K, cost:bits_per_1k_tokens=C); the first is the reference. Default: "
        "study.query_study.QUERY_POLICIES_STUDIED (every, the issue's thresholds and cap, "
        "then the discover variants).",
    ),
    conditions: str = typer.Option(
        "eig:alpha=1:beta=0,eig:alpha=0.75:beta=0.25,eig:alpha=0.5:beta=0.5,"
        "eig:alpha=0.25:beta=0.75,eig:alpha=0:beta=1",
        help="Planner specs (comma list); default the five EIG weightings.",
    ),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every arm."),
    executor: str = typer.Option("local", help="local (process pool) or serial."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    concurrency: int = CONCURRENCY_OPTION,
    save_traces: bool = SAVE_TRACES_OPTION,
    backend: str | None = BACKEND_OPTION,
    model: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
) -> None:
    """Compare query policies on paired seeds: queries, tokens, cost, convergence, accuracy.

    Each policy runs the search study in OUT/policies/<policy> (resumable); the comparison
    goes to OUT/query_summary.csv, query_report.md and query_frontier.png.
    """
    from vlmsearch.planning.query_policy import make_query_policy
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.query_study import QUERY_POLICIES_STUDIED, run_query_study

    # the VLM flags are aliases of backend.* (options.FLAG_KEYS); the study's VLM is the
    # preset's backend section (`query_spec` builds its BackendSpec from the preset)
    p = effective_preset(
        preset, sets, backend=backend, model=model, base_url=base_url, capabilities=capabilities
    )
    specs = (
        list(QUERY_POLICIES_STUDIED)
        if policies is None
        else [s.strip() for s in policies.split(",") if s.strip()]
    )
    for s in specs:
        make_query_policy(s)  # a bad spec fails here, before any file
    conds = parse_conditions(conditions)
    check_seed_range(seed, trials)
    limits = client_limits(p.backend.kind, concurrency, None, None, p.backend.capabilities)
    make_executor(executor, workers=workers, concurrency=concurrency)
    check_workers(workers)
    check_out_dir(out)
    study_backend(p, yes, "the query study")  # checked, and a remote VLM asks first
    res = run_query_study(
        p,
        out,
        trials=trials,
        seed=seed,
        policies=specs,
        conditions=conds,
        executor=executor,
        workers=workers,
        progress=progress,
        concurrency=limits.concurrency,
        save_traces=save_traces,
    )
    typer.echo((out / "query_report.md").read_text(encoding="utf-8"))
    typer.echo(
        f"{len(res.trials)} trials in {res.elapsed_s:.1f} s; wrote {out}/query_summary.csv, "
        "query_report.md, query_frontier.png"
    )
