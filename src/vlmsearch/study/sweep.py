"""Parameter sweeps: a grid of preset overrides × search conditions on paired seeds.

``vlmsearch study sweep --grid sensor.image_radius=0,1 --grid vlm.persistent_rate=0,0.1
--conditions random,coverage,eig:alpha=0.5:beta=0.5 --trials 40`` runs every grid cell
(the cartesian product of the ``--grid`` values, applied with `config.apply_overrides` on
top of the base preset) × every condition × trials 0..T−1 with environment seed
``seed + i`` — the same environments in every cell and condition, so differences between
cells are paired. Each cell is calibrated first on its own setting (the calibration
split, like `reproduce`), unless ``calibrate=False``.

Resumable exactly like the search study: every finished trial is appended durably to
``trials.jsonl``; ``trials.csv``, ``cells.csv`` and the heatmaps are rebuilt from it, and a
rerun with the same arguments continues where a killed one stopped (other arguments on
the same folder are refused). ``cells.csv`` has one row per grid cell × condition: the
swept values, n, converged / correct / accuracy among converged with 95 % Wilson
intervals, mean time to resolution (non-converged counted at T_max), candidates
discovered, VLM queries and the failure-class rates.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.config import (
    Preset,
    _annotation,
    override_keys,
    parse_override,
)
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition
from vlmsearch.study.engine import StudySpec, cell_key, run_study
from vlmsearch.study.stats import time_to_resolution, wilson_interval
from vlmsearch.study.trial import FAILURE_CLASSES, TIMING_FIELDS, TRIAL_FIELDS
from vlmsearch.util import atomic_write

__all__ = [
    "MAX_CALIBRATIONS_WITHOUT_CONFIRMATION",
    "MAX_CELLS",
    "MAX_RUNS",
    "MAX_RUNS_WITHOUT_CONFIRMATION",
    "GridAxis",
    "SweepResult",
    "check_sweep_size",
    "count_cells",
    "grid_cells",
    "parse_grid",
    "run_sweep",
    "summarize_cells",
]

#: A sweep of more trial runs than this needs an explicit yes (`--yes`).
MAX_RUNS_WITHOUT_CONFIRMATION = 10_000
#: ... and so does one of more per-cell calibrations than this (each fits an observation
#: model on `calibration_targets` renders: 500 cost about as much as 25 quick trials).
MAX_CALIBRATIONS_WITHOUT_CONFIRMATION = 100
#: Never more cells or trial runs than these, even with --yes: every cell is a preset and
#: every run a task held in memory, and 10^4 cells x 10^2 runs each is weeks of CPU.
MAX_CELLS = 10_000
MAX_RUNS = 1_000_000
#: The preset sections a sweep varies (a sweep runs one robot; --trials sets the trials).
SWEEP_SECTIONS = ("world", "sensor", "blur", "search", "vlm")
_PAIR = re.compile(r"\(?\s*(-?\d+)\s*[,:]\s*(-?\d+)\s*\)?")


@dataclass(frozen=True)
class GridAxis:
    """One swept preset field: its ``SECTION.FIELD`` key and the values as written."""

    key: str
    values: tuple[str, ...]


def _split_values(text: str) -> list[str]:
    """Comma-separated values; a comma inside parentheses belongs to its value ("(2,3)")."""
    values, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            values.append(text[start:i].strip())
            start = i + 1
    return [*values, text[start:].strip()]


def _pair_value(key: str, value: str) -> str:
    """A pair-valued key's value, ``X:Y`` or ``(X,Y)`` (or none), written ``(X,Y)``."""
    if value.lower() in ("none", "null"):
        return value
    m = _PAIR.fullmatch(value)
    if m is None:
        raise ConfigError(
            f"--grid {key}: {value!r} is not a pair; write {key}=2:3,5:5 (or '{key}=(2,3),(5,5)')"
        )
    return f"({int(m.group(1))},{int(m.group(2))})"


def parse_grid(items: Sequence[str]) -> tuple[GridAxis, ...]:
    """``KEY=V1,V2,...`` items → axes; a bad key, value or repeat: one-line `ConfigError`.

    Each value is parsed by the field's type now, before any work; two spellings of one
    value (``0.4`` and ``0.40``) are refused rather than run as two cells. A pair-valued
    key (``world.start``, ``world.n_candidates_range``) takes ``X:Y`` or ``(X,Y)`` values;
    any other value with commas of its own goes in parentheses: ``(uniform:1,20)``.
    """
    if not items:
        raise ConfigError("a sweep needs at least one --grid KEY=V1,V2,...")
    axes: list[GridAxis] = []
    for item in items:
        key, sep, vals = str(item).partition("=")
        key = key.strip()
        if not sep or not vals.strip():
            raise ConfigError(f"--grid {item!r}: write KEY=V1,V2,... (e.g. sensor.radius=0,1)")
        if key.partition(".")[0] not in SWEEP_SECTIONS:
            hint = " (--trials sets the trials per cell)" if key == "trials" else ""
            raise ConfigError(
                f"--grid {key}: not a field a sweep can vary{hint}; sweep a SECTION.FIELD of "
                f"{', '.join(SWEEP_SECTIONS)} (`vlmsearch study sweep --set help` lists them)"
            )
        if key in {a.key for a in axes}:
            raise ConfigError(f"--grid {key} is given twice; list all its values in one --grid")
        values = _split_values(vals)
        if any(not v for v in values):
            raise ConfigError(f"--grid {item!r}: empty value")
        section, _, name = key.partition(".")
        if key not in override_keys(section):
            valid = ", ".join(override_keys(section))
            raise ConfigError(f"--grid {key}: unknown key; valid keys: {valid}")
        if _annotation(section, name).startswith("tuple[int"):
            values = [_pair_value(key, v) for v in values]
        else:  # "(uniform:1,20)": parentheses only protect the commas of one value
            values = [v[1:-1].strip() if v[:1] + v[-1:] == "()" else v for v in values]
        seen: dict[Any, str] = {}
        for v in values:
            try:
                typed = parse_override(f"{key}={v}")[2]
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("--set ", "--grid ", 1)) from None
            if typed in seen:
                same = "is repeated" if seen[typed] == v else f"and {seen[typed]!r} are one value"
                raise ConfigError(f"--grid {key}: {v!r} {same}; give each value once")
            seen[typed] = v
        axes.append(GridAxis(key, tuple(values)))
    return tuple(axes)


def count_cells(axes: Sequence[GridAxis]) -> int:
    """The number of grid cells (the product of the axis lengths), without building them."""
    return math.prod(len(a.values) for a in axes)


def check_sweep_size(
    axes: Sequence[GridAxis], n_conditions: int, n_trials: int, calibrate: bool, yes: bool
) -> tuple[int, int]:
    """(trial runs, calibrations) of a sweep, counted before anything is built.

    Over `MAX_CELLS` cells or `MAX_RUNS` runs: refused. Over `MAX_RUNS_WITHOUT_CONFIRMATION`
    runs or `MAX_CALIBRATIONS_WITHOUT_CONFIRMATION` calibrations: refused without `yes`.
    """
    n_cells = count_cells(axes)
    n_runs = n_cells * n_conditions * n_trials
    n_cal = n_cells if calibrate else 0
    if n_cells > MAX_CELLS:
        raise ConfigError(
            f"this sweep has {n_cells} grid cells; at most {MAX_CELLS} are allowed: "
            "sweep fewer values"
        )
    if n_runs > MAX_RUNS:
        raise ConfigError(
            f"this sweep runs {n_runs} trials; at most {MAX_RUNS} are allowed: use fewer "
            "cells, conditions or --trials"
        )
    if not yes and (
        n_runs > MAX_RUNS_WITHOUT_CONFIRMATION or n_cal > MAX_CALIBRATIONS_WITHOUT_CONFIRMATION
    ):
        raise ConfigError(
            f"this sweep runs {n_runs} trials and {n_cal} per-cell calibrations (more than "
            f"{MAX_RUNS_WITHOUT_CONFIRMATION} trials or {MAX_CALIBRATIONS_WITHOUT_CONFIRMATION}"
            " calibrations); pass --yes to run it anyway"
        )
    return n_runs, n_cal


def grid_cells(axes: Sequence[GridAxis]) -> list[tuple[tuple[str, str], ...]]:
    """Every grid cell as ((key, value), ...) in grid order (last axis fastest)."""
    return [
        tuple(zip([a.key for a in axes], combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


@dataclass
class SweepResult:
    out_dir: Path
    trials: pd.DataFrame
    cells: pd.DataFrame
    resumed: bool
    n_new: int
    wall_s: float


def _rate(k: int, n: int) -> tuple[float, float, float]:
    lo, hi = wilson_interval(k, n)
    return (k / n if n else float("nan")), lo, hi


def summarize_cells(
    trials: pd.DataFrame,
    axes: Sequence[GridAxis],
    conditions: Sequence[Condition],
    t_max: dict[str, int],
) -> pd.DataFrame:
    """One row per grid cell × condition (see the module docstring for the columns)."""
    rows = []
    for cell in grid_cells(axes):
        key = cell_key(cell)
        for cond in conditions:
            d = trials[(trials["cell"] == key) & (trials["condition"] == cond.key)]
            n = len(d)
            if n == 0:
                continue
            conv = d["converged"].astype(bool)
            corr = d["correct"].astype(bool)
            row: dict[str, Any] = {k: v for k, v in cell}
            row.update({"cell": key, "condition": cond.key, "label": cond.label, "n": n})
            for name, k, m in (
                ("converged", int(conv.sum()), n),
                ("correct", int(corr.sum()), n),
                ("accuracy_among_converged", int((conv & corr).sum()), int(conv.sum())),
            ):
                r, lo, hi = _rate(k, m)
                row.update({name: r, f"{name}_ci_low": lo, f"{name}_ci_high": hi})
            steps = time_to_resolution(d["steps"], conv, t_max[key])
            row["mean_time"] = float(steps.mean())
            row["mean_candidates_discovered"] = float(d["candidates_discovered"].mean())
            row["mean_vlm_queries"] = float(d["vlm_queries"].mean())
            for fc in FAILURE_CLASSES:
                row[f"rate_{fc}"] = float((d["failure_class"] == fc).mean())
            rows.append(row)
    return pd.DataFrame(rows)


def write_tables(
    out: Path,
    records: list[dict[str, Any]],
    axes: Sequence[GridAxis],
    conditions: Sequence[Condition],
    t_max: dict[str, int],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """trials.csv, timing.csv and cells.csv from the records (cell, condition, trial order)."""
    cols = ["cell", *TRIAL_FIELDS]
    full = pd.DataFrame(records, columns=list(dict.fromkeys(cols + list(TIMING_FIELDS))))
    trials = full[cols]
    atomic_write(out / "trials.csv", lambda p: trials.to_csv(p, index=False))
    atomic_write(
        out / "timing.csv", lambda p: full[["cell", *TIMING_FIELDS]].to_csv(p, index=False)
    )
    cells = summarize_cells(full, axes, conditions, t_max)
    atomic_write(out / "cells.csv", lambda p: cells.to_csv(p, index=False))
    return full, cells


def sweep_spec(
    base: Preset,
    axes: Sequence[GridAxis],
    conditions: Sequence[Condition],
    *,
    trials: int | None = None,
    seed: int = 0,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    calibrate: bool = True,
    calibration_targets: int = 500,
    share_calibration: bool = False,
    kind: str = "sweep",
) -> StudySpec:
    """The sweep as data: the grid's cells (preset overrides) x conditions x paired seeds."""
    n_trials = trials if trials is not None else base.trials
    backend = backend or BackendSpec()
    record = {
        "grid": [dataclasses.asdict(a) for a in axes],
        "conditions": [dataclasses.asdict(c) for c in conditions],
        "trials": n_trials,
        "seed": seed,
        "interface": interface or base.search.interface,
        "backend": backend.to_dict(),
        # the cached per-cell calibrations are fitted on `calibration_targets` targets: a
        # rerun with another number must not reuse them under its own name
        "calibrate": calibrate,
        "calibration_targets": calibration_targets if calibrate else None,
    }
    return StudySpec(
        kind=kind,
        preset=base,
        conditions=tuple(conditions),
        cells=tuple(grid_cells(axes)),
        trials=n_trials,
        seed=seed,
        interface=interface,
        backend=backend,
        calibrate=calibrate,
        calibration_targets=calibration_targets,
        share_calibration=share_calibration,
        record=record,
    )


def run_sweep(
    base: Preset,
    axes: Sequence[GridAxis],
    conditions: Sequence[Condition],
    out_dir: Path,
    *,
    trials: int | None = None,
    seed: int = 0,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    calibrate: bool = True,
    calibration_targets: int = 500,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    yes: bool = False,
    progress: bool = True,
    plot: bool = True,
    on_stage: Callable[[str], None] | None = None,
    share_calibration: bool = False,
    concurrency: int = 1,
    rpm: float | None = None,
    tpm: float | None = None,
    save_traces: bool = False,
) -> SweepResult:
    """Run (or resume) a sweep; see the module docstring. Bad arguments fail before any work.

    `share_calibration`: one calibration for every cell (`count-study`), fitted inside the
    run's lock after its configuration is checked, like the per-cell ones. `concurrency`,
    `rpm`/`tpm` and `save_traces` (``cells/NNN/traces/``) as in every study (`run_study`).
    """
    n_trials = trials if trials is not None else base.trials
    check_sweep_size(axes, len(conditions), n_trials, calibrate, yes)  # counted, not built
    spec = sweep_spec(base, axes, conditions, trials=n_trials, seed=seed, interface=interface,
                      backend=backend, calibrate=calibrate,
                      calibration_targets=calibration_targets,
                      share_calibration=share_calibration)  # fmt: skip
    t_max = {k: p.search.t_max for k, p in spec.presets().items()}  # validates every cell

    def tables(out: Path, records: list[dict[str, Any]]) -> tuple[pd.DataFrame, pd.DataFrame]:
        return write_tables(out, records, axes, conditions, t_max)

    run = run_study(spec, out_dir, tables, executor=executor, workers=workers, address=address,
                    concurrency=concurrency, rpm=rpm, tpm=tpm, save_traces=save_traces,
                    progress=progress, desc="sweep", on_stage=on_stage)  # fmt: skip
    full, cell_table = run.tables
    if plot and len(cell_table):
        from vlmsearch.study.sweep_plots import plot_sweep

        plot_sweep(cell_table, axes, run.out_dir)
    return SweepResult(run.out_dir, full, cell_table, run.resumed, run.n_new, run.wall_s)
