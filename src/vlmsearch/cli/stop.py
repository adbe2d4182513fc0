"""`vlmsearch study calibrate-stop` (certify a stopping threshold) and `study stop`."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli.checks import check_out_dir, check_out_file, check_workers, number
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

__all__ = ["calibrate_stop"]


commands = command_app()


@commands.command("calibrate-stop")
def calibrate_stop(
    preset: str = typer.Option("paper", help="Preset name."),
    sets: list[str] | None = SET_OPTION,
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
    executor: str = typer.Option("local", help="local (process pool), serial, or ray."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    backend: str | None = BACKEND_OPTION,
    model_name: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
) -> None:
    """Choose λ̂ so that P(wrong declaration | stop) ≤ eps with probability ≥ 1 − delta.

    Runs calibration episodes of the preset and planner on seeds disjoint from every study
    seed, records each posterior trajectory, and selects the threshold by Learn-then-Test
    (binomial tail p-values, fixed-sequence testing). Use the file with
    `vlmsearch study search --stop risk:EPS --stop-calibration FILE`.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.study.conditions import parse_condition
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.stop_calibration import run_stop_calibration

    p = effective_preset(
        preset,
        sets,
        backend=backend,
        model=model_name,
        base_url=base_url,
        capabilities=capabilities,
    )
    cond = parse_condition(planner)
    make_executor(executor, workers=workers)
    check_workers(workers)
    check_out_file(out, "--out")
    spec = study_backend(p, yes, "the calibration", with_vlm=False)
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
        backend=spec,
        executor=executor,
        workers=workers,
    )
    res.save(out)
    at = res.evidence["at_lam"]
    typer.echo(
        f"λ̂ = {res.lam:.6g} for eps={res.eps:g}, delta={res.delta:g}: {at['n_stop']} of "
        f"{episodes} calibration episodes stop there, {at['n_wrong']} wrong (p = {at['p']:.3g}); "
        f"wrote {out} — use --stop {res.spec}"
    )


@commands.command("stop")
def stop_study(
    preset: str = typer.Option("paper", help="Preset name."),
    sets: list[str] | None = SET_OPTION,
    conditions: str = typer.Option(
        "eig:alpha=1:beta=0,eig:alpha=0.75:beta=0.25,eig:alpha=0.5:beta=0.5,"
        "eig:alpha=0.25:beta=0.75,eig:alpha=0:beta=1",
        help="Planner specs (comma list); default the five EIG weightings.",
    ),
    trials: int = typer.Option(40, min=1, help="Held-out trials per condition and rule."),
    episodes: int = typer.Option(200, min=1, help="Calibration episodes per condition."),
    eps: str = typer.Option("0.05,0.1", help="Comma list of target error rates for risk:EPS."),
    delta: float = typer.Option(
        0.1,
        callback=number(0.0, 1.0, lo_open=True, hi_open=True),
        help="Probability that a bound may fail, in (0, 1).",
    ),
    calibration: Path | None = typer.Option(None, help="Calibration JSON (observation model)."),
    out: Path = typer.Option(Path("results/stop-study"), "--out", "-o", help="Output folder."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    concurrency: int = CONCURRENCY_OPTION,
    save_traces: bool = SAVE_TRACES_OPTION,
    backend: str | None = BACKEND_OPTION,
    model_name: str | None = MODEL_OPTION,
    base_url: str | None = BASE_URL_OPTION,
    capabilities: str | None = CAPABILITIES_OPTION,
    yes: bool = YES_OPTION,
) -> None:
    """threshold:η against certified risk:EPS on held-out seeds, per planner condition."""
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.errors import ConfigError
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.stop_study import run_stop_study

    p = effective_preset(
        preset,
        sets,
        backend=backend,
        model=model_name,
        base_url=base_url,
        capabilities=capabilities,
    )
    conds = parse_conditions(conditions)
    try:
        eps_values = tuple(float(e) for e in eps.split(",") if e.strip())
    except ValueError:
        raise ConfigError(f"--eps {eps!r}: a comma list of numbers in (0, 1)") from None
    if not eps_values or not all(0 < e < 1 for e in eps_values) or not 0 < delta < 1:
        raise ConfigError("--eps values and --delta must be in (0, 1)")
    limits = client_limits(p.backend.kind, concurrency, None, None, p.backend.capabilities)
    check_workers(workers)
    check_out_dir(out)
    spec = study_backend(p, yes, "the stop study", with_vlm=False)
    model = (
        None
        if calibration is None
        else load_observation_model(calibration, p.search.interface, p.world.vocabulary).to_dict()
    )
    say = lambda line: typer.echo(line, err=True)  # noqa: E731
    table = run_stop_study(p, conds, out, trials=trials, episodes=episodes, eps_values=eps_values,
                           delta=delta, observation_model=model, backend=spec, workers=workers,
                           progress=progress, on_stage=say, concurrency=limits.concurrency,
                           save_traces=save_traces)  # fmt: skip
    typer.echo((out / "stop_report.md").read_text())
    typer.echo(f"wrote {out}/stop_summary.csv and stop_report.md ({len(table)} rows)")
