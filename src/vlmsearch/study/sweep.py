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
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import (
    Preset,
    _annotation,
    apply_overrides,
    override_keys,
    parse_override,
)
from vlmsearch.errors import ConfigError
from vlmsearch.planning.query_policy import make_query_policy
from vlmsearch.planning.stopping import make_stop_rule
from vlmsearch.study.conditions import Condition
from vlmsearch.study.executors import make_executor
from vlmsearch.study.metrics import wilson_interval
from vlmsearch.study.pending import PendingTrials
from vlmsearch.study.preflight import check_runs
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
    "MAX_CALIBRATIONS_WITHOUT_CONFIRMATION",
    "MAX_CELLS",
    "MAX_RUNS",
    "MAX_RUNS_WITHOUT_CONFIRMATION",
    "GridAxis",
    "SweepResult",
    "cell_key",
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
                f"{', '.join(SWEEP_SECTIONS)} (`vlmsearch sweep --set help` lists them)"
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
    share: bool = False,
) -> dict[str, dict[str, Any]]:
    """Each cell's fitted observation model (cached in cells/<n>/calibration.json).

    With `share`, one calibration (the first cell's) is copied into every cell's folder:
    the count study's axes change nothing a calibration sees.
    """
    import shutil

    from vlmsearch.belief.calibration_format import load_calibration

    models: dict[str, dict[str, Any]] = {}
    paths = [out / "cells" / f"{i:03d}" / "calibration.json" for i in range(len(presets))]
    have = next((p for p in paths if p.exists()), None) if share else None
    for i, (key, preset) in enumerate(presets.items()):
        path = paths[i]
        if share and have is not None and not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(have, path)
        if path.exists():
            cal = load_calibration(path)
        elif share:
            say("calibrating once for every cell")
            cal = _calibrate(preset, backend.for_preset(preset), interface, n_targets, seed)
            cal.save(path)
            have = path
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
    share_calibration: bool = False,
) -> SweepResult:
    """Run (or resume) a sweep; see the module docstring. Bad arguments fail before any work.

    `share_calibration`: one calibration for every cell (`count-study`), fitted inside the
    run's lock after its configuration is checked, like the per-cell ones.
    """
    t0 = time.perf_counter()
    say = on_stage or (lambda _line: None)
    n_trials = trials if trials is not None else base.trials
    check_sweep_size(axes, len(conditions), n_trials, calibrate, yes)  # counted, not built
    cells = grid_cells(axes)
    presets = {cell_key(c): cell_preset(base, c) for c in cells}  # validates every cell
    for p in presets.values():  # rule and policy specs too, before any file is written
        make_stop_rule(p.search.stop, p.search.eta)
        make_query_policy(p.search.query_policy)
        check_single_robot(p)
        get_vocabulary(p.world.vocabulary)  # a swept vocabulary file is read now, not per cell
    check_seeds(seed, n_trials)
    ex = make_executor(executor, workers=workers, address=address)  # fails before any work
    interface = interface or base.search.interface
    backend = backend or BackendSpec()
    check_runs(presets.values(), conditions, seed=seed, interface=interface)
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
    keys: tuple[str, ...] = ("study", "preset", "grid", "conditions", "trials", "seed", "interface")
    keys += ("backend",)
    # the cached per-cell calibrations are fitted on `calibration_targets` targets: a rerun
    # with another number must not reuse them under its own name
    keys += ("calibrate", "calibration_targets")
    with study_lock(out):
        resumed = check_or_write_config(out, config, key_fields=keys)
        models: dict[str, dict[str, Any] | None] = dict.fromkeys(presets)
        if calibrate:
            models.update(
                _calibrations(
                    out,
                    presets,
                    backend,
                    interface,
                    calibration_targets,
                    seed,
                    say,
                    share_calibration,
                )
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
