"""`vlmsearch study baselines`: the field's baselines beside EIG on paired seeds.

Formerly `baseline-study` (a hidden alias).
"""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["baseline_study"]


commands = command_app()


@study_command(
    commands, "baselines", without={"rpm", "tpm", "address"},
    helps={"executor": "local (process pool), serial, or ray."},
)  # fmt: skip
def baseline_study(
    *,
    trials: int | None = trials_option(
        "Trials of Random, Coverage, Frontier, Greedy, EIG (default 40)."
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
    opts: StudyOptions,
) -> None:
    """Run (or resume) the side-by-side study of docs/baselines.md; write baselines.csv/.png.

    Each group (field, pouct, pouct-1s) is a search study in its own sub-folder of OUT.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.cli.search import backend_spec
    from vlmsearch.planning.pouct import MISSING, pomdp_available
    from vlmsearch.study.baselines import default_groups, run_baseline_study, table_lines

    p = opts.effective(trials=trials, default_trials=40)
    with_pouct = pouct and pomdp_available()
    if pouct and not with_pouct:
        typer.echo(f"POUCT skipped: {MISSING}", err=True)
    groups = default_groups(p.trials, pouct_trials, pouct_slow_trials, pouct=with_pouct)
    for g in groups:
        g.conditions()  # every spec checked before any file is written
    check_seed_range(seed, max(g.trials for g in groups))
    ready = opts.prepare(p, "the baseline study", out=out)
    spec = ready.backend or backend_spec(p, None, False)
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, p.search.interface, p.world.vocabulary).to_dict()
    )
    res = run_baseline_study(
        p, out, groups, seed=seed, backend=spec, calibration=model,
        calibration_path=None if calibration is None else str(calibration),
        **opts.engine(ready.limits),
    )  # fmt: skip
    typer.echo("\n".join(table_lines(res.table)))
    typer.echo(f"wrote {out}/baselines.csv, baselines.png")
