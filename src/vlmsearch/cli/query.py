"""`vlmsearch study query`: query policies (every, selective, decisive, budget) x EIG weightings.

Formerly `query-study` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["query_study"]


commands = command_app()


@study_command(commands, "query", without={"address", "rpm", "tpm"})
def query_study(
    *,
    trials: int | None = trials_option("Paired trials per weighting and policy (default 40)."),
    out: Path = typer.Option(
        Path("results/query-study"), "--out", "-o", help="Output folder (resumable)."
    ),
    policies: str | None = typer.Option(
        None,
        help="Comma list of query policy specs (every, selective:tau=T[:discover=true], "
        "decisive:tau=T[:lookahead=K], budget:k=K, cost:bits_per_1k_tokens=C); the first is "
        "the reference. Default: "
        "study.query_study.QUERY_POLICIES_STUDIED (every, the issue's thresholds and cap, "
        "then the discover variants).",
    ),
    conditions: str = typer.Option(
        "eig:alpha=1:beta=0,eig:alpha=0.75:beta=0.25,eig:alpha=0.5:beta=0.5,"
        "eig:alpha=0.25:beta=0.75,eig:alpha=0:beta=1",
        help="Planner specs (comma list); default the five EIG weightings.",
    ),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every arm."),
    opts: StudyOptions,
) -> None:
    """Compare query policies on paired seeds: queries, tokens, cost, convergence, accuracy.

    Each policy runs the search study in OUT/policies/<policy> (resumable); the comparison
    goes to OUT/query_summary.csv, query_report.md and query_frontier.png.
    """
    from vlmsearch.planning.query_policy import make_query_policy
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.query_study import QUERY_POLICIES_STUDIED, run_query_study

    # the VLM flags are aliases of backend.* (options.FLAG_KEYS); the study's VLM is the
    # preset's backend section (`query_spec` builds its BackendSpec from the preset)
    p = opts.effective(trials=trials, default_trials=40)
    specs = (
        list(QUERY_POLICIES_STUDIED)
        if policies is None
        else [s.strip() for s in policies.split(",") if s.strip()]
    )
    for s in specs:
        make_query_policy(s)  # a bad spec fails here, before any file
    conds = parse_conditions(conditions)
    check_seed_range(seed, p.trials)
    ready = opts.prepare(p, "the query study", out=out)  # a remote VLM asks first
    res = run_query_study(
        p,
        out,
        trials=p.trials,
        seed=seed,
        policies=specs,
        conditions=conds,
        **opts.engine(ready.limits),
    )
    typer.echo((out / "query_report.md").read_text(encoding="utf-8"))
    typer.echo(
        f"{len(res.trials)} trials in {res.elapsed_s:.1f} s; wrote {out}/query_summary.csv, "
        "query_report.md, query_frontier.png"
    )
