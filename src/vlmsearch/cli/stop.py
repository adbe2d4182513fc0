"""`vlmsearch study calibrate-stop` (certify a stopping threshold) and `study stop`."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import number
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app

__all__ = ["calibrate_stop"]


commands = command_app()


@study_command(
    commands,
    "calibrate-stop",
    without={"rpm", "tpm", "address"},
    helps={"executor": "local (process pool), serial, or ray."},
)
def calibrate_stop(
    *,
    planner: str = typer.Option(
        "eig:alpha=0.5:beta=0.5", help="Planner spec the threshold is certified for."
    ),
    episodes: int = typer.Option(200, min=1, help="Calibration episodes (seeds 1 000 000 + i)."),
    eps: float = typer.Option(
        0.05,
        callback=number(0.0, 1.0, lo_open=True, hi_open=True),
        help="Target error rate among declared episodes, in (0, 1).",
    ),
    delta: float = typer.Option(
        0.1,
        callback=number(0.0, 1.0, lo_open=True, hi_open=True),
        help="Allowed probability that the bound fails, in (0, 1).",
    ),
    calibration: Path | None = typer.Option(
        None, help="Calibration JSON (observation model) the study will use; default: parametric."
    ),
    out: Path = typer.Option(
        Path("stop.json"), "--out", "-o", help="Where to write the threshold."
    ),
    opts: StudyOptions,
) -> None:
    """Choose λ̂ so that P(wrong declaration | stop) ≤ eps with probability ≥ 1 − delta.

    Runs calibration episodes of the preset and planner on seeds disjoint from every study
    seed, records each posterior trajectory, and selects the threshold by Learn-then-Test
    (binomial tail p-values, fixed-sequence testing). Use the file with
    `vlmsearch study search --stop risk:EPS --stop-calibration FILE`. The episodes run on
    the study engine in the folder beside OUT (OUT's stem + .study/: trial log, lock): a
    killed run resumes, a rerun for another --eps or --delta reuses them. With
    --save-traces, each episode's trace goes to STEM.study/traces/.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.cli.checks import check_out_dir
    from vlmsearch.study.conditions import parse_condition
    from vlmsearch.study.stop_calibration import run_stop_calibration, study_folder
    from vlmsearch.study.store import check_study_kind

    p = opts.effective()
    cond = parse_condition(planner)
    ready = opts.prepare(p, "the calibration", out=out, out_file=True, with_vlm=False)
    folder = study_folder(out)
    check_out_dir(folder)
    check_study_kind(folder, "calibrate-stop")
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, p.search.interface, p.world.vocabulary).to_dict()
    )
    res = run_stop_calibration(
        p,
        cond,
        episodes=episodes,
        eps=eps,
        delta=delta,
        observation_model=model,
        backend=ready.backend,
        executor=opts.executor,
        workers=opts.workers,
        concurrency=ready.limits.concurrency,
        save_traces=str(folder / "traces") if opts.save_traces else None,
        out=folder,
        progress=opts.progress,
    )
    res.save(out)
    at = res.evidence["at_lam"]
    typer.echo(
        f"λ̂ = {res.lam:.6g} for eps={res.eps:g}, delta={res.delta:g}: {at['n_stop']} of "
        f"{episodes} calibration episodes stop there, {at['n_wrong']} wrong (p = {at['p']:.3g}); "
        f"wrote {out} — use --stop {res.spec}"
    )


@study_command(
    commands,
    "stop",
    without={"rpm", "tpm", "address"},
    helps={"executor": "local (process pool), serial, or ray."},
)
def stop_study(
    *,
    conditions: str = typer.Option(
        "eig:alpha=1:beta=0,eig:alpha=0.75:beta=0.25,eig:alpha=0.5:beta=0.5,"
        "eig:alpha=0.25:beta=0.75,eig:alpha=0:beta=1",
        help="Planner specs (comma list); default the five EIG weightings.",
    ),
    trials: int | None = trials_option("Held-out trials per condition and rule (default 40)."),
    episodes: int = typer.Option(200, min=1, help="Calibration episodes per condition."),
    eps: str = typer.Option("0.05,0.1", help="Comma list of target error rates for risk:EPS."),
    delta: float = typer.Option(
        0.1,
        callback=number(0.0, 1.0, lo_open=True, hi_open=True),
        help="Probability that a bound may fail, in (0, 1).",
    ),
    calibration: Path | None = typer.Option(None, help="Calibration JSON (observation model)."),
    out: Path = typer.Option(Path("results/stop-study"), "--out", "-o", help="Output folder."),
    opts: StudyOptions,
) -> None:
    """threshold:η against certified risk:EPS on held-out seeds, per planner condition."""
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.errors import ConfigError
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.stop_study import run_stop_study

    p = opts.effective(trials=trials, default_trials=40)
    conds = parse_conditions(conditions)
    try:
        eps_values = tuple(float(e) for e in eps.split(",") if e.strip())
    except ValueError:
        raise ConfigError(f"--eps {eps!r}: a comma list of numbers in (0, 1)") from None
    if not eps_values or not all(0 < e < 1 for e in eps_values) or not 0 < delta < 1:
        raise ConfigError("--eps values and --delta must be in (0, 1)")
    ready = opts.prepare(p, "the stop study", out=out, with_vlm=False)
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, p.search.interface, p.world.vocabulary).to_dict()
    )
    say = lambda line: typer.echo(line, err=True)  # noqa: E731
    table = run_stop_study(p, conds, out, trials=p.trials, episodes=episodes, eps_values=eps_values,
                           delta=delta, observation_model=model, backend=ready.backend,
                           on_stage=say, **opts.engine(ready.limits))  # fmt: skip
    typer.echo((out / "stop_report.md").read_text())
    typer.echo(f"wrote {out}/stop_summary.csv and stop_report.md ({len(table)} rows)")
