"""`vlmsearch calibrate-stop`: certify a stopping threshold on calibration episodes."""

from __future__ import annotations

from pathlib import Path

import typer

from vlmsearch.cli import app
from vlmsearch.cli.options import SET_OPTION, effective_preset

__all__ = ["calibrate_stop"]


@app.command("calibrate-stop")
def calibrate_stop(
    preset: str = typer.Option("paper", help="Preset name."),
    sets: list[str] | None = SET_OPTION,
    planner: str = typer.Option(
        "eig:alpha=0.5:beta=0.5", help="Planner spec the threshold is certified for."
    ),
    episodes: int = typer.Option(200, min=1, help="Calibration episodes (seeds 1 000 000 + i)."),
    eps: float = typer.Option(0.05, help="Target error rate among declared episodes, in (0, 1)."),
    delta: float = typer.Option(0.1, help="Allowed probability that the bound fails, in (0, 1)."),
    calibration: Path | None = typer.Option(
        None, help="Calibration JSON (observation model) the study will use; default: parametric."
    ),
    out: Path = typer.Option(Path("stop.json"), "--out", help="Where to write the threshold."),
    executor: str = typer.Option("local", help="local (process pool), serial, or ray."),
    workers: int | None = typer.Option(None, min=1, help="Worker processes (default: all CPUs)."),
) -> None:
    """Choose λ̂ so that P(wrong declaration | stop) ≤ eps with probability ≥ 1 − delta.

    Runs calibration episodes of the preset and planner on seeds disjoint from every study
    seed, records each posterior trajectory, and selects the threshold by Learn-then-Test
    (binomial tail p-values, fixed-sequence testing). Use the file with
    `search-study --stop risk:EPS --stop-calibration FILE`.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.study.conditions import parse_condition
    from vlmsearch.study.executors import make_executor
    from vlmsearch.study.stop_calibration import run_stop_calibration

    p = effective_preset(preset, sets)
    cond = parse_condition(planner)
    make_executor(executor, workers=workers)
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
