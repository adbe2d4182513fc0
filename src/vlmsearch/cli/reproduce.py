"""`vlmsearch reproduce`: calibration -> interface study -> search study -> report.md."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from vlmsearch.cli.checks import check_out_dir, check_seed_range, check_workers, seed_option
from vlmsearch.cli.client import (
    BACKEND_OPTION,
    BASE_URL_OPTION,
    CAPABILITIES_OPTION,
    CONCURRENCY_OPTION,
    MODEL_OPTION,
    RPM_OPTION,
    TPM_OPTION,
    client_limits,
)
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset, sets_field

commands = command_app()


@commands.command("reproduce")
def reproduce(
    out: Path = typer.Option(Path("results/reproduce"), "--out", "-o", help="Output folder."),
    quick: bool = typer.Option(False, "--quick", help="Small version (well under a minute)."),
    preset: str = typer.Option("paper", help="Preset of all three stages (paper, quick)."),
    interface: str = typer.Option("direct-score", help="Interface the search uses (paper: DS)."),
    seed: int = seed_option(0, "Seed of every stage."),
    trials: int | None = typer.Option(None, min=1, help="Override trials per condition."),
    workers: int | None = typer.Option(None, min=1, help="Search worker processes."),
    executor: str = typer.Option("local", help="local, serial or ray."),
    backend: str | None = BACKEND_OPTION,
    model: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask before paid requests."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bars."),
    concurrency: int = CONCURRENCY_OPTION,
    rpm: float | None = RPM_OPTION,
    tpm: float | None = TPM_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    sets: list[str] | None = SET_OPTION,
    blocks: int = typer.Option(
        0,
        help="Also run the search study on N held-out seed blocks (block b: seeds "
        "SEED + b*TRIALS on) and report the §V-B numbers per block and pooled.",
    ),
) -> None:
    """Run calibration, the interface study and the search study; write DIR/report.md.

    All three stages use the effective preset (--preset, then --set): targets, embedded
    VLM and search; `--set trials=N` is --trials N.
    """
    from vlmsearch.cli.search import confirm_cost, print_summary
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.fidelity import check_blocks
    from vlmsearch.study.reproduce import FULL, QUICK
    from vlmsearch.study.reproduce import reproduce as run_reproduce
    from vlmsearch.vlm.interfaces import get_interface

    p = effective_preset(
        preset, sets, backend=backend, model=model, base_url=base_url, capabilities=capabilities
    )  # FLAG_KEYS
    b = p.backend
    if trials is None and sets_field(sets, "trials"):
        trials = p.trials
    # every argument of every stage is checked before the first stage spends a query
    get_interface(interface)
    check_blocks(blocks)
    check_seed_range(seed, (trials or (QUICK if quick else FULL).trials) * (blocks + 1))
    limits = client_limits(b.kind, concurrency, rpm, tpm, b.capabilities)
    make_executor(executor, workers=workers, concurrency=concurrency)
    check_workers(workers)
    check_out_dir(out)

    def confirm(plan: Any) -> None:
        typer.echo(f"interface study: {plan.interface_plan.describe()}", err=True)
        confirm_cost(plan.spec, plan.interface, plan.search_trials, yes)

    result = run_reproduce(
        out,
        quick=quick,
        preset=p,
        interface=interface,
        seed=seed,
        trials=trials,
        workers=workers,
        executor=executor,
        backend=b.kind,
        model=b.model,
        base_url=b.base_url,
        progress=progress,
        confirm=confirm if b.kind == "openai" else None,
        on_stage=typer.echo,
        concurrency=limits.concurrency,
        rpm=limits.rpm,
        tpm=limits.tpm,
        capabilities=b.capabilities,
        blocks=blocks,
    )
    print_summary(result.summary)
    typer.echo(result.usage)
    if result.fidelity is not None:
        typer.echo(f"wrote {out}/fidelity.csv ({blocks} held-out blocks)")
    typer.echo(f"wrote {out}/report.md (total {result.timings['total']:.1f} s)")
