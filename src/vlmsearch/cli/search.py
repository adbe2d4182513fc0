"""`vlmsearch study search` (formerly `search-study`): the search study (paper §V-B)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vlmsearch.cli import confirm, fail
from vlmsearch.cli.checks import check_cache, check_out_dir, check_seed_range, seed_option
from vlmsearch.cli.common import StudyOptions, study_command, trials_option
from vlmsearch.cli.lazy import command_app
from vlmsearch.config import Preset
from vlmsearch.study.conditions import Condition, parse_conditions

commands = command_app()


if TYPE_CHECKING:  # pragma: no cover - typing only; imported on use to keep --help fast
    import pandas as pd

    from vlmsearch.study.backends import BackendSpec

#: Rough VLM queries per trial for the pre-flight cost estimate of a real VLM
#: (the paper reports 13-16 per trial for the EIG planners; Random/Coverage query more).
EST_QUERIES_PER_TRIAL = 25


def backend_spec(
    preset: Preset, cache: Path | None, replay: bool, *, with_vlm: bool = True
) -> BackendSpec:
    """The study's `BackendSpec`: `preset`'s `backend` section (and with `with_vlm` its
    `vlm` section), plus where answers come from (--cache, --replay).

    The VLM flags are already in the preset (`options.FLAG_KEYS`), so ``--backend X`` and
    ``--set backend.kind=X`` make one spec. For ``openai`` without a base URL,
    $OPENAI_BASE_URL is resolved here (as the openai client resolves it), so config.json
    records the server the study talked to.
    """
    from vlmsearch.config import BackendConfig
    from vlmsearch.study.backends import BackendSpec

    if replay and cache is None:
        fail("--replay needs --cache PATH")
    check_cache(cache)
    b = preset.backend
    spec = BackendSpec(cache_path=str(cache) if cache else None, replay=replay)
    if with_vlm:
        spec = spec.for_preset(preset)
    else:  # the backend section alone (the sweep builds each cell's VLM with its preset)
        kind = None if b.kind == BackendConfig().kind else b.kind  # as recorded before
        spec = dataclasses.replace(
            spec, kind=kind, model=b.model, base_url=b.base_url, capabilities=b.capabilities
        )
    if spec.backend_kind == "openai":
        from vlmsearch.vlm.client.openai_wire import resolve_base_url

        spec = dataclasses.replace(spec, base_url=resolve_base_url(spec.base_url))
    return spec


def confirm_cost(spec: BackendSpec, interface: str, n_trials: int, yes: bool) -> None:
    """Print the expected number of VLM queries and their estimated cost; ask unless `yes`."""
    from vlmsearch.study.backends import build_backend
    from vlmsearch.study.interface_plan import plan_study
    from vlmsearch.study.targets import make_target_set

    backend = build_backend(spec)
    one = plan_study(backend, [interface], {"one": make_target_set(1, split="eval", seed=0)})
    n = n_trials * EST_QUERIES_PER_TRIAL
    cost = "unknown" if one.cost_usd is None else f"~${one.cost_usd * n:.2f}"
    typer.echo(
        f"about {n} VLM queries ({one.n_requests * n} requests, ~{EST_QUERIES_PER_TRIAL} per "
        f"trial) to {getattr(backend, 'model', '?')} with {interface}; estimated cost {cost} "
        "(cached answers are free)",
        err=True,
    )
    confirm("Send these requests?", yes)


@study_command(commands, "search")
def search_study(
    *,
    trials: int | None = trials_option("Trials per condition (default: the preset's)."),
    out: Path = typer.Option(
        Path("results/search"), "--out", "-o", help="Output folder (resumable)."
    ),
    conditions: str = typer.Option(
        "paper",
        help="Comma list of planner specs NAME or NAME:key=value:... (random, coverage, "
        "eig:alpha=0.5:beta=0.5; see `vlmsearch list planners`); 'paper' = the seven.",
    ),
    seed: int = seed_option(0, "Base seed; trial i uses seed + i in every condition."),
    interface: str | None = typer.Option(None, help="Elicitation interface (default: preset)."),
    calibration: Path | None = typer.Option(
        None, help="Calibration JSON from `vlmsearch study calibrate`."
    ),
    cache: Path | None = typer.Option(None, help="SQLite response cache file."),
    replay: bool = typer.Option(False, help="Answer only from --cache; no backend call."),
    stop: str | None = typer.Option(
        None,
        help="Stopping rule: threshold:ETA (the paper's, default threshold at search.eta) or "
        "risk:EPS with --stop-calibration (P(wrong | stop) <= EPS, certified).",
    ),
    stop_calibration: Path | None = typer.Option(
        None, help="Threshold file from `vlmsearch study calibrate-stop` for --stop risk:EPS."
    ),
    opts: StudyOptions,
) -> None:
    """Run (or resume) the search-and-identify study; write trials, summary and figure.

    OUT/config.json records the effective preset (after --set); resuming a folder with a
    different one is refused.
    """
    from vlmsearch.belief.calibration_format import load_observation_model
    from vlmsearch.study.backends import build_backend
    from vlmsearch.study.report import usage_line
    from vlmsearch.study.search_study import run_search_study
    from vlmsearch.study.store import check_study_kind
    from vlmsearch.vlm.base import is_local
    from vlmsearch.vlm.interfaces import get_interface

    # --trials and the VLM flags are --set aliases (`options.FLAG_KEYS`); --interface stays
    # an argument (a stop certificate and config.json record it beside the preset)
    p = opts.effective(trials=trials)
    conds = parse_conditions(conditions)
    iface = interface or p.search.interface
    get_interface(iface)
    check_seed_range(seed, p.trials)
    # before any file or query
    limits = opts.limits(p)
    check_out_dir(out)
    check_study_kind(out, "search")
    spec = backend_spec(p, cache, replay)
    model_dict = (
        None
        if calibration is None
        else load_observation_model(calibration, iface, p.world.vocabulary).to_dict()
    )
    p = resolve_stop(p, stop, stop_calibration, conds, iface, spec, model_dict)
    n = p.trials
    if not replay and not is_local(build_backend(spec)):
        confirm_cost(spec, iface, n * len(conds), opts.yes)
    res = run_search_study(
        p,
        conds,
        out,
        trials=n,
        seed=seed,
        interface=iface,
        backend=spec,
        calibration=model_dict,
        calibration_path=str(calibration) if calibration else None,
        **opts.engine(limits),
        rpm=limits.rpm,
        tpm=limits.tpm,
    )
    print_summary(res.summary)
    typer.echo(usage_line(res.summary, getattr(build_backend(spec), "capabilities", None)))
    typer.echo(
        f"{'resumed; ' if res.resumed else ''}{res.n_new} new trials in {res.wall_s:.1f} s; "
        f"wrote {out}/trials.csv, summary.csv, outcomes.png"
    )


def resolve_stop(
    p: Preset,
    stop: str | None,
    stop_file: Path | None,
    conds: Sequence[Condition],
    interface: str,
    spec: BackendSpec,
    model: dict[str, Any] | None,
) -> Preset:
    """The preset with `--stop` in force; ``risk:EPS`` becomes ``risk:eps=EPS:lam=λ̂``.

    The threshold file must have been calibrated for this preset, the (single) planner of
    the study, the interface, the backend and the observation model.
    """
    import dataclasses

    from vlmsearch.planning.stopping import make_stop_rule
    from vlmsearch.registry import parse_spec
    from vlmsearch.study.stop_calibration import load_stop_calibration, setting_of

    if stop is None:
        if stop_file is not None:
            fail("--stop-calibration needs --stop risk:EPS")
        return p
    name = stop.split(":", 1)[0].strip().lower()
    certified = name == "risk" and "lam" not in parse_spec(stop, positional=("eps",)).params
    if stop_file is not None and not certified:  # it would be ignored: say so instead
        fail(
            f"--stop-calibration applies only to --stop risk:EPS (a threshold it certifies); "
            f"--stop {stop} does not read it"
        )
    if certified:
        if stop_file is None:
            fail(
                f"--stop {stop} needs --stop-calibration FILE from `vlmsearch study calibrate-stop`"
            )
        if len(conds) != 1:
            fail("a risk-controlled threshold is certified for one planner: give one condition")
        eps = float(parse_spec(stop, positional=("eps",)).params.get("eps", 0.05))
        cal = load_stop_calibration(
            stop_file, expect=setting_of(p, conds[0], interface, spec, model)
        )
        if abs(cal.eps - eps) > 1e-12:
            fail(f"{stop_file} certifies eps={cal.eps:g}, not {eps:g}")
        stop = cal.spec
    make_stop_rule(stop, p.search.eta)  # bad specs fail here, before any file
    return dataclasses.replace(p, search=dataclasses.replace(p.search, stop=stop))


def print_summary(summary: pd.DataFrame) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="search-and-identify study")
    for col in (
        "condition",
        "converged",
        "correct",
        "acc|conv",
        "time [95% CI]",
        "cand.",
        "VLM q.",
    ):
        t.add_column(col, justify="right" if col != "condition" else "left")
    for _, r in summary.iterrows():
        acc = r["accuracy_among_converged"]
        t.add_row(
            r["label"],
            f"{100 * r['converged_rate']:.0f}%",
            f"{100 * r['correct_rate']:.0f}%",
            "—" if acc != acc else f"{100 * acc:.0f}%",
            f"{r['mean_time']:.0f} [{r['time_ci_low']:.0f}, {r['time_ci_high']:.0f}]",
            f"{r['mean_candidates_discovered']:.1f}",
            f"{r['mean_vlm_queries']:.1f}",
        )
    Console(width=max(110, Console().width)).print(t)
