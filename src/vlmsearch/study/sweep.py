"""Parameter sweeps: a grid of preset overrides × search conditions on paired seeds.

``vlmsearch sweep --grid sensor.image_radius=0,1 --grid vlm.persistent_rate=0,0.1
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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset, apply_overrides, parse_override
from vlmsearch.errors import ConfigError
from vlmsearch.planning.query_policy import make_query_policy
from vlmsearch.planning.stopping import make_stop_rule
from vlmsearch.study.conditions import Condition
from vlmsearch.study.executors import make_executor
from vlmsearch.study.metrics import wilson_interval
from vlmsearch.study.pending import PendingTrials
from vlmsearch.study.search_study import (
    FAILURE_CLASSES,
    TIMING_FIELDS,
    TRIAL_FIELDS,
    BackendSpec,
    TrialTask,
    check_seeds,
    check_single_robot,
    run_trial_tasks,
)
from vlmsearch.study.store import TrialLog, atomic_write, check_or_write_config, study_lock
from vlmsearch.util import package_version
from vlmsearch.world.attributes import get_vocabulary

__all__ = [
    "MAX_RUNS_WITHOUT_CONFIRMATION",
    "GridAxis",
    "SweepResult",
    "cell_key",
    "grid_cells",
    "parse_grid",
    "run_sweep",
    "summarize_cells",
]

#: A sweep of more trial runs than this needs an explicit yes (`--yes`).
MAX_RUNS_WITHOUT_CONFIRMATION = 10_000


@dataclass(frozen=True)
class GridAxis:
    """One swept preset field: its ``SECTION.FIELD`` key and the values as written."""

    key: str
    values: tuple[str, ...]


def parse_grid(items: Sequence[str]) -> tuple[GridAxis, ...]:
    """``KEY=V1,V2,...`` items → axes; empty grid, repeated key or bad value: `ConfigError`."""
    if not items:
        raise ConfigError("a sweep needs at least one --grid KEY=V1,V2,...")
    axes: list[GridAxis] = []
    for item in items:
        key, sep, vals = str(item).partition("=")
        key = key.strip()
        if not sep or not vals.strip():
            raise ConfigError(f"--grid {item!r}: write KEY=V1,V2,... (e.g. sensor.radius=0,1)")
        if key in {a.key for a in axes}:
            raise ConfigError(f"--grid {key} is given twice; list all its values in one --grid")
        values = tuple(v.strip() for v in vals.split(","))
        if any(not v for v in values) or len(set(values)) != len(values):
            raise ConfigError(f"--grid {item!r}: empty or repeated value")
        for v in values:
            parse_override(f"{key}={v}")  # key and value type checked now, before any work
        axes.append(GridAxis(key, values))
    return tuple(axes)


def grid_cells(axes: Sequence[GridAxis]) -> list[tuple[tuple[str, str], ...]]:
    """Every grid cell as ((key, value), ...) in grid order (last axis fastest)."""
    return [
        tuple(zip([a.key for a in axes], combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


def cell_key(cell: Sequence[tuple[str, str]]) -> str:
    """A cell's stable id: ``sensor.radius=0;vlm.persistent_rate=0.1``."""
    return ";".join(f"{k}={v}" for k, v in cell)


def cell_preset(base: Preset, cell: Sequence[tuple[str, str]]) -> Preset:
    """The base preset with the cell's overrides applied (the dataclasses check the values)."""
    return apply_overrides(base, [f"{k}={v}" for k, v in cell])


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
            steps = np.where(conv, d["steps"], t_max[key]).astype(float)
            row["mean_time"] = float(steps.mean())
            row["mean_candidates_discovered"] = float(d["candidates_discovered"].mean())
            row["mean_vlm_queries"] = float(d["vlm_queries"].mean())
            for fc in FAILURE_CLASSES:
                row[f"rate_{fc}"] = float((d["failure_class"] == fc).mean())
            rows.append(row)
    return pd.DataFrame(rows)


def _write_tables(
    out: Path,
    log: TrialLog,
    axes: Sequence[GridAxis],
    conditions: Sequence[Condition],
    t_max: dict[str, int],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    cols = ["cell", *TRIAL_FIELDS]
    full = pd.DataFrame(log.records(), columns=list(dict.fromkeys(cols + list(TIMING_FIELDS))))
    cell_order = {cell_key(c): i for i, c in enumerate(grid_cells(axes))}
    cond_order = {c.key: i for i, c in enumerate(conditions)}
    if len(full):
        full = full.assign(
            _c=full["cell"].map(cell_order), _k=full["condition"].map(cond_order)
        ).sort_values(["_c", "_k", "trial"])
        full = full.drop(columns=["_c", "_k"]).reset_index(drop=True)
    trials = full[cols]
    atomic_write(out / "trials.csv", lambda p: trials.to_csv(p, index=False))
    atomic_write(
        out / "timing.csv", lambda p: full[["cell", *TIMING_FIELDS]].to_csv(p, index=False)
    )
    cells = summarize_cells(full, axes, conditions, t_max)
    atomic_write(out / "cells.csv", lambda p: cells.to_csv(p, index=False))
    return full, cells


def _calibrations(
    out: Path,
    presets: dict[str, Preset],
    backend: BackendSpec,
    interface: str,
    n_targets: int,
    seed: int,
    say: Callable[[str], None],
) -> dict[str, dict[str, Any]]:
    """Each cell's fitted observation model (cached in cells/<n>/calibration.json)."""
    from vlmsearch.belief.calibration_format import load_calibration

    models: dict[str, dict[str, Any]] = {}
    for i, (key, preset) in enumerate(presets.items()):
        path = out / "cells" / f"{i:03d}" / "calibration.json"
        if path.exists():
            cal = load_calibration(path)
        else:
            say(f"calibrating cell {i + 1}/{len(presets)}: {key}")
            cal = _calibrate(preset, backend.for_preset(preset), interface, n_targets, seed)
            cal.save(path)
        models[key] = cal.observation_model.to_dict()
    return models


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
) -> SweepResult:
    """Run (or resume) a sweep; see the module docstring. Bad arguments fail before any work."""
    t0 = time.perf_counter()
    say = on_stage or (lambda _line: None)
    cells = grid_cells(axes)
    presets = {cell_key(c): cell_preset(base, c) for c in cells}  # validates every cell
    for p in presets.values():  # rule and policy specs too, before any file is written
        make_stop_rule(p.search.stop, p.search.eta)
        make_query_policy(p.search.query_policy)
        check_single_robot(p)
        get_vocabulary(p.world.vocabulary)  # a swept vocabulary file is read now, not per cell
    n_trials = trials if trials is not None else base.trials
    n_runs = len(cells) * len(conditions) * n_trials
    if n_runs > MAX_RUNS_WITHOUT_CONFIRMATION and not yes:
        raise ConfigError(
            f"this sweep runs {n_runs} trials (> {MAX_RUNS_WITHOUT_CONFIRMATION}); "
            "pass --yes to run it anyway"
        )
    check_seeds(seed, n_trials)
    ex = make_executor(executor, workers=workers, address=address)  # fails before any work
    interface = interface or base.search.interface
    backend = backend or BackendSpec()
    out = Path(out_dir)
    config = {
        "study": "sweep",
        "preset": base.to_dict(),
        "grid": [dataclasses.asdict(a) for a in axes],
        "conditions": [dataclasses.asdict(c) for c in conditions],
        "trials": n_trials,
        "seed": seed,
        "interface": interface,
        "backend": backend.to_dict(),
        "calibrate": calibrate,
        "calibration_targets": calibration_targets if calibrate else None,
        "package_version": package_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    keys = ("study", "preset", "grid", "conditions", "trials", "seed", "interface", "backend")
    with study_lock(out):
        resumed = check_or_write_config(out, config, key_fields=(*keys, "calibrate"))
        models: dict[str, dict[str, Any] | None] = dict.fromkeys(presets)
        if calibrate:
            models.update(
                _calibrations(out, presets, backend, interface, calibration_targets, seed, say)
            )
        log = TrialLog(out / "trials.jsonl", ("cell", "condition", "trial"), required=TRIAL_FIELDS)
        cell_keys = list(presets)
        templates = [  # one per cell; each pending task gets its condition, trial and seed
            TrialTask(
                preset=preset.to_dict(),
                condition=conditions[0],
                trial=0,
                seed=seed,
                interface=interface,
                backend=backend.for_preset(preset),
                observation_model=models[key],
            )
            for key, preset in presets.items()
            if conditions
        ]
        cell_of = {k: g for g, k in enumerate(cell_keys)}
        done = ((cell_of.get(r["cell"], -1), r["condition"], r["trial"]) for r in log.records())
        tasks = PendingTrials(templates, conditions, n_trials, seed, done)  # built lazily
        t_max = {k: p.search.t_max for k, p in presets.items()}

        def flush() -> None:
            _write_tables(out, log, axes, conditions, t_max)

        n_new = run_trial_tasks(
            ex,
            tasks,
            log,
            "sweep",
            progress,
            flush,
            record=lambda idx, rec: {"cell": cell_keys[tasks.cell(idx)], **rec},
        )
        full, cell_table = _write_tables(out, log, axes, conditions, t_max)
        if plot and len(cell_table):
            from vlmsearch.study.sweep_plots import plot_sweep

            plot_sweep(cell_table, axes, out)
    return SweepResult(out, full, cell_table, resumed, n_new, time.perf_counter() - t0)


def _calibrate(preset: Preset, spec: BackendSpec, interface: str, n_targets: int, seed: int) -> Any:
    """Fit one cell's calibration on the calibration split rendered as that cell renders."""
    from vlmsearch.study.calibration_study import run_calibration
    from vlmsearch.study.interface_answers import preset_blur
    from vlmsearch.study.search_study import build_backend

    return run_calibration(
        build_backend(spec),
        interface,
        n_targets=n_targets,
        vocabulary=preset.world.vocabulary,
        seed=seed,
        blur=preset_blur(preset.blur),
        image_size=preset.world.image_size,
        appearance_jitter=preset.world.appearance_jitter,
        preset=preset,
    )
