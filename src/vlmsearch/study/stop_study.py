"""The stopping-rule study (`vlmsearch study stop`): threshold:0.95 against risk:EPS.

For each planner condition: `run_stop_calibration` on calibration seeds (disjoint from the
study's; the episodes a ``calibrate-stop`` study of the engine in ``stop/<condition>.study/``),
one certified λ̂ per ε; then held-out seeds 0..T−1 with ``threshold:ETA`` and
every certified ``risk:eps=ε:lam=λ̂`` — one study of the engine (`study.engine`), a cell per
condition and rule, each run's search-study tables in ``runs/<run>/``. `stop_summary.csv` has, per
condition and rule: the threshold in force, n, declared (converged) rate, error among
declared trials, correct rate — each with its 95 % Wilson interval — and the mean time to
resolution (non-declared trials counted at T_max). `stop_report.md` renders it. A rule
whose λ̂ cannot be certified with the given calibration episodes is reported as such.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition
from vlmsearch.study.engine import StudySpec, check_seeds, check_single_robot, run_study
from vlmsearch.study.preflight import check_runs
from vlmsearch.study.search_study import write_tables
from vlmsearch.study.stats import time_to_resolution, wilson_interval
from vlmsearch.study.stop_calibration import (
    CALIBRATION_SEED_BASE,
    StopCalibration,
    StopCalibrationError,
    load_stop_calibration,
    run_stop_calibration,
    setting_of,
    stop_trajectories,
)
from vlmsearch.study.store import check_or_write_config, check_study_kind, study_lock
from vlmsearch.util import atomic_write, atomic_write_text, package_version

__all__ = ["run_stop_study", "stop_report_lines"]


def _calibration_dir(out: Path, cond: Condition) -> Path:
    """The study folder of one condition's calibration episodes."""
    return out / "stop" / f"{cond.key}.study"


def _trajectories(
    out: Path,
    preset: Preset,
    cond: Condition,
    episodes: int,
    backend: BackendSpec,
    model: dict[str, Any] | None,
    workers: int | None,
    executor: str = "local",
    progress: bool = False,
) -> tuple[list[list[float]], list[list[bool]]]:
    """The condition's calibration trajectories: a study of the engine in
    ``stop/<condition>.study/`` (kind ``calibrate-stop``, as `calibrate-stop`'s folder).

    Its trial log is what a rerun after a crash, or for another ε, reads back instead of
    repeating the episodes; its config.json keys it by the setting and the episode count.
    """
    return stop_trajectories(preset, cond, episodes=episodes, backend=backend,
                             observation_model=model, executor=executor, workers=workers,
                             out=_calibration_dir(out, cond),
                             progress=progress)  # fmt: skip


def _cached(
    path: Path, setting: dict[str, Any], eps: float, delta: float, episodes: int
) -> StopCalibration | None:
    """The certificate at `path` if it was made from all of these inputs, else None.

    The file is a cache keyed by everything λ̂ depends on — the setting (preset, planner,
    interface, VLM, observation model), ε, δ and the number of calibration episodes — so
    a rerun with another δ or episode count calibrates again instead of reporting the old
    λ̂ under the new numbers.
    """
    if not path.exists():
        return None
    try:
        cal = load_stop_calibration(path, expect=setting)
    except StopCalibrationError as exc:
        if not path.exists() or "was calibrated for another" not in str(exc):
            raise  # corrupt: say so rather than silently recompute over it
        return None
    made_on = cal.evidence.get("n_episodes")
    same = cal.eps == float(eps) and cal.delta == float(delta) and made_on == episodes
    return cal if same else None


def _rules(
    out: Path,
    preset: Preset,
    cond: Condition,
    eps_values: Sequence[float],
    delta: float,
    episodes: int,
    model: dict[str, Any] | None,
    backend: BackendSpec,
    workers: int | None,
    say: Callable[[str], None],
    executor: str = "local",
    progress: bool = False,
) -> list[tuple[str, str | None, str]]:
    """(rule label, stop spec or None when not certified, note) for one condition."""
    rules: list[tuple[str, str | None, str]] = [
        (f"threshold:{preset.search.eta:g}", f"threshold:{preset.search.eta:g}", "the paper's")
    ]
    trajectories = None  # one set of calibration episodes serves every eps
    setting = setting_of(preset, cond, preset.search.interface, backend, model)
    for eps in eps_values:
        path = out / "stop" / f"{cond.key}_eps{eps:g}.json"
        label = f"risk:{eps:g}"
        cal = _cached(path, setting, eps, delta, episodes)
        if cal is None:
            say(f"calibrating {label} for {cond.label} on {episodes} episodes")
            if trajectories is None:
                trajectories = _trajectories(out, preset, cond, episodes, backend, model,
                                             workers, executor, progress)  # fmt: skip
            try:
                cal = run_stop_calibration(preset, cond, episodes=episodes, eps=eps, delta=delta,
                                           backend=backend, observation_model=model,
                                           trajectories=trajectories)  # fmt: skip
            except ConfigError as exc:
                rules.append((label, None, str(exc)))
                continue
            cal.save(path)
        at = cal.evidence.get("at_lam", {})
        note = f"λ̂ = {cal.lam:.4g} ({at.get('n_wrong')} wrong of {at.get('n_stop')} stopped)"
        rules.append((label, cal.spec, note))
    return rules


def run_stop_study(
    preset: Preset,
    conditions: Sequence[Condition],
    out_dir: Path,
    *,
    trials: int = 40,
    episodes: int = 200,
    eps_values: Sequence[float] = (0.05, 0.1),
    delta: float = 0.1,
    observation_model: dict[str, Any] | None = None,
    backend: BackendSpec | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_stage: Callable[[str], None] | None = None,
    concurrency: int = 1,
    save_traces: bool = False,
    executor: str = "local",
) -> pd.DataFrame:
    """Run the study (module docstring); write stop_summary.csv and stop_report.md.

    Like every study, the folder holds one stop study (config.json, ``study: stop``), one
    run at a time (`study_lock`), and resumes only with the same arguments; every setting
    is checked before the first file is written.
    """
    t0 = time.perf_counter()
    say = on_stage or (lambda _line: None)
    out = Path(out_dir)
    backend = (backend or BackendSpec()).for_preset(preset)
    eps_values = _check(preset, conditions, trials, episodes, eps_values, delta, workers,
                        observation_model)  # fmt: skip
    config = {
        "study": "stop",
        "preset": preset.to_dict(),
        "conditions": [dataclasses.asdict(c) for c in conditions],
        "trials": trials,
        "episodes": episodes,
        "eps": list(eps_values),
        "delta": delta,
        "observation_model": observation_model,
        "backend": backend.to_dict(),
        "package_version": package_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    from vlmsearch.study.executors import make_executor

    make_executor(executor, workers=workers, concurrency=concurrency)  # before any file
    keys = ("study", "preset", "conditions", "trials", "episodes", "eps", "delta")
    for cond in conditions:  # a calibration folder of another kind fails before any file
        check_study_kind(_calibration_dir(out, cond), "calibrate-stop")
    with study_lock(out):
        check_or_write_config(out, config, key_fields=(*keys, "observation_model", "backend"))
        table = _run(out, preset, conditions, trials, episodes, eps_values, delta,
                     observation_model, backend, workers, progress, say,
                     concurrency=concurrency, save_traces=save_traces,
                     executor=executor)  # fmt: skip
    say(f"stop study in {time.perf_counter() - t0:.0f} s")
    return table


def _check(
    preset: Preset,
    conditions: Sequence[Condition],
    trials: int,
    episodes: int,
    eps_values: Sequence[float],
    delta: float,
    workers: int | None,
    model: dict[str, Any] | None,
) -> tuple[float, ...]:
    """Every argument checked (`ConfigError`) before the folder is touched; the ε values."""
    eps = tuple(float(e) for e in eps_values)
    for name, v in (*(("eps", e) for e in eps), ("delta", delta)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < 1:
            raise ConfigError(f"--{name} must be in (0, 1), got {v!r}")
    if not eps or not conditions:
        raise ConfigError("the stop study needs at least one --eps and one condition")
    for name, n in (("trials", trials), ("episodes", episodes)):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"--{name} must be an integer >= 1, got {n!r}")
    check_seeds(0, trials)
    check_seeds(CALIBRATION_SEED_BASE, episodes)
    check_single_robot(preset)
    run = dataclasses.replace(preset, search=dataclasses.replace(preset.search, stop=None))
    check_runs([run], conditions, interface=preset.search.interface, observation_model=model)
    return eps


def _run(
    out: Path,
    preset: Preset,
    conditions: Sequence[Condition],
    trials: int,
    episodes: int,
    eps_values: Sequence[float],
    delta: float,
    observation_model: dict[str, Any] | None,
    backend: BackendSpec,
    workers: int | None,
    progress: bool,
    say: Callable[[str], None],
    *,
    concurrency: int = 1,
    save_traces: bool = False,
    executor: str = "local",
) -> pd.DataFrame:
    rules = {c.key: _rules(out, preset, c, eps_values, delta, episodes, observation_model,
                           backend, workers, say, executor, progress)
             for c in conditions}  # fmt: skip
    spec = _runs_spec(preset, conditions, rules, trials, backend, observation_model)
    t_max = preset.search.t_max  # a stopping rule changes no horizon
    by_cond = {c.key: [c] for c in conditions}

    def tables(out: Path, records: list[dict[str, Any]]) -> dict[str, pd.DataFrame]:
        """Each (condition, rule) run's search-study tables in ``runs/<run>/``."""
        made = {}
        for name, only in zip(spec.keys, spec.cell_conditions or (), strict=True):
            mine = [r for r in records if r["cell"] == name]
            conds = by_cond[(only or ("",))[0]]
            made[name] = write_tables(out / "runs" / name, mine, conds, t_max)[0]
        return made

    run = run_study(spec, out, tables, executor=executor, workers=workers, progress=progress,
                    desc="stop study",
                    concurrency=concurrency, save_traces=save_traces, held=True)  # fmt: skip
    rows = []
    for cond in conditions:
        for label, stop, note in rules[cond.key]:
            row: dict[str, Any] = {"condition": cond.key, "label": cond.label, "rule": label,
                                   "stop": stop, "note": note}  # fmt: skip
            if stop is None:
                rows.append(row)
                continue
            d = run.tables[_run_name(cond, label, stop)]
            n = len(d)
            conv = d["converged"].astype(bool)
            wrong = conv & ~d["correct"].astype(bool)
            for name, k, m in (
                ("declared", int(conv.sum()), n),
                ("error_among_declared", int(wrong.sum()), int(conv.sum())),
                ("correct", int(d["correct"].astype(bool).sum()), n),
            ):
                lo, hi = wilson_interval(k, m)
                row.update({name: k / m if m else float("nan"), f"{name}_ci_low": lo,
                            f"{name}_ci_high": hi})  # fmt: skip
            row["n"] = n
            row["mean_time"] = float(time_to_resolution(d["steps"], conv, t_max).mean())
            rows.append(row)
    table = pd.DataFrame(rows)
    atomic_write(out / "stop_summary.csv", lambda path: table.to_csv(path, index=False))
    text = "\n".join(stop_report_lines(table, preset, trials, episodes, delta))
    atomic_write_text(out / "stop_report.md", text + "\n")
    return table


def _run_name(cond: Condition, label: str, stop: str) -> str:
    """The run folder of one condition and rule (keyed by λ̂ too: another certified
    threshold is another run)."""
    lam = "" if stop == label else "_" + stop.rsplit(":", 1)[-1].replace("=", "")
    return f"{cond.key}_{label.replace(':', '')}{lam}"


def _runs_spec(
    preset: Preset,
    conditions: Sequence[Condition],
    rules: dict[str, list[tuple[str, str | None, str]]],
    trials: int,
    backend: BackendSpec,
    observation_model: dict[str, Any] | None,
) -> StudySpec:
    """The held-out runs as data: a cell per condition and certified rule (``search.stop``)
    that runs only its condition, on seeds 0..trials-1."""
    runs = [(c, label, stop) for c in conditions for label, stop, _ in rules[c.key] if stop]
    return StudySpec(
        kind="stop",
        preset=preset,
        conditions=tuple(conditions),
        cells=tuple((("search.stop", str(stop)),) for _, _, stop in runs),
        names=tuple(_run_name(c, label, str(stop)) for c, label, stop in runs),
        cell_conditions=tuple((c.key,) for c, _, _ in runs),
        trials=trials,
        backend=backend,
        calibration=observation_model,
    )


def _pct(x: Any) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def stop_report_lines(
    table: pd.DataFrame, preset: Preset, trials: int, episodes: int, delta: float
) -> list[str]:
    """Markdown of the study: one row per condition and rule."""
    lines = [
        "# Stopping rules: the paper's threshold against a certified risk bound",
        "",
        f"Preset `{preset.name}`; {trials} held-out trials (seeds 0–{trials - 1}) per condition "
        f"and rule; risk thresholds certified on {episodes} calibration episodes (seeds "
        f"1 000 000+) with δ = {delta:g}. Intervals are 95 % Wilson.",
        "",
        "| condition | rule | threshold | declared | error among declared | correct | mean time |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        if r.get("stop") is None or (isinstance(r.get("stop"), float) and np.isnan(r["stop"])):
            lines.append(f"| {r['label']} | {r['rule']} | not certified | — | — | — | — |")
            continue

        def ci(name: str, r: Any = r) -> str:
            return (f"{_pct(r[name])} [{_pct(r[f'{name}_ci_low'])}, "
                    f"{_pct(r[f'{name}_ci_high'])}]")  # fmt: skip

        lines.append(
            f"| {r['label']} | {r['rule']} | {r['note']} | {ci('declared')} "
            f"| {ci('error_among_declared')} | {ci('correct')} | {r['mean_time']:.0f} |"
        )
    uncertified = [r for _, r in table.iterrows() if not isinstance(r.get("stop"), str)]
    if uncertified:
        lines += ["", "Not certified: " + "; ".join(
            f"{r['label']} {r['rule']}: {r['note']}" for r in uncertified)]  # fmt: skip
    return lines
