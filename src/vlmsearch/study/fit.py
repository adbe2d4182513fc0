"""Fitting the `paper` preset to the paper's *baseline* numbers (`vlmsearch study fit`).

The paper leaves the sensor, the camera and the VLM's error model open. We choose at
most three free parameters (`FIT_GRID`) on top of fixed choices (`FIT_FIXED`) and fit
them to the baseline numbers only — Random's and Coverage's convergence (§V-B) and the
interface study's pooled accuracy (§V-A) — so that every EIG row of the study stays a
prediction. For each grid cell: a sweep of Random and Coverage on paired seeds (each cell
calibrated on its own setting) and a Direct-Score interface study on the evaluation split;
the objective is the sum of squared residuals in percentage points

    (conv_Random − 20.0)² + (conv_Coverage − 72.7)² + dist(acc_interface, [89, 93])²

(dist = 0 inside the band). `fit.csv` ranks every cell; the best one is the fitted point
(docs/fit.md records the run that chose the `paper` preset).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.config import Preset, apply_overrides
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.engine import cell_key, cell_preset
from vlmsearch.study.sweep import GridAxis, grid_cells, run_sweep
from vlmsearch.util import atomic_write

__all__ = [
    "FIT_FIXED",
    "FIT_GRID",
    "FIT_TARGETS_PP",
    "fit_objective",
    "run_fit",
]

#: Choices held fixed during the fit (documented in docs/fit.md): objects keep a persistent
#: appearance, the VLM misreads some of them persistently (with independent lapses lowered
#: so the per-answer accuracy stays in the paper's band).
FIT_FIXED: tuple[str, ...] = (
    "world.appearance_jitter=1.0",
    "vlm.persistence=0.85",
    "vlm.lapse_sharp=0.005",
    "vlm.lapse_degraded=0.03",
)

#: The free parameters and the values tried (three at most).
FIT_GRID: tuple[str, ...] = (
    "sensor.p_detect=0.4,0.6,0.9",
    "blur.distance_slope=0,0.3,0.6",
    "vlm.persistent_rate=0.05,0.1",
)

#: The baseline numbers fitted, in percent.
FIT_TARGETS_PP: dict[str, Any] = {"random": 20.0, "coverage": 72.7, "interface_band": (89.0, 93.0)}


def fit_objective(random_pp: float, coverage_pp: float, accuracy_pp: float) -> float:
    """Sum of squared residuals (pp²) against `FIT_TARGETS_PP` (see the module docstring)."""
    lo, hi = FIT_TARGETS_PP["interface_band"]
    band = 0.0 if lo <= accuracy_pp <= hi else min(abs(accuracy_pp - lo), abs(accuracy_pp - hi))
    r = random_pp - FIT_TARGETS_PP["random"]
    c = coverage_pp - FIT_TARGETS_PP["coverage"]
    return float(r * r + c * c + band * band)


def _interface_accuracy(preset: Preset, n_targets: int, seed: int) -> float:
    """Pooled Direct-Score accuracy on the evaluation split rendered as `preset` renders."""
    from vlmsearch.study.backends import BackendSpec, build_backend
    from vlmsearch.study.interface_answers import make_study_targets, preset_blur
    from vlmsearch.study.interface_study import run_interface_study

    backend = build_backend(BackendSpec().for_preset(preset))
    targets = make_study_targets(
        n_targets,
        preset.world.vocabulary,
        seed=seed,
        blur=preset_blur(preset.blur),
        image_size=preset.world.image_size,
        appearance_jitter=preset.world.appearance_jitter,
        sharp_twin=False,
    )
    res = run_interface_study(backend, ["direct-score"], targets, seed=seed, n_boot=0,
                              progress=False, figure=False)  # fmt: skip
    return float(res.pooled()["accuracy"].iloc[0])


def run_fit(
    out: Path,
    *,
    base: Preset,
    fixed: Sequence[str] = FIT_FIXED,
    grid: Sequence[str] = FIT_GRID,
    trials: int = 40,
    interface_targets: int = 500,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    on_stage: Callable[[str], None] | None = None,
    executor: str = "local",
    concurrency: int = 1,
    save_traces: bool = False,
) -> pd.DataFrame:
    """Run the fit (module docstring); write ``fit.csv`` ranked by the objective and return it."""
    from vlmsearch.study.sweep import parse_grid

    t0 = time.perf_counter()
    say = on_stage or (lambda _line: None)
    start = apply_overrides(base, list(fixed))
    axes: tuple[GridAxis, ...] = parse_grid(list(grid))
    conds = parse_conditions("random,coverage")
    # the VLM is `base`'s backend section here and in `_interface_accuracy`; executor,
    # concurrency and traces are the sweep's (OUT/sweep)
    res = run_sweep(start, axes, conds, Path(out) / "sweep", trials=trials, seed=seed,
                    executor=executor, workers=workers, progress=progress, on_stage=say,
                    concurrency=concurrency, save_traces=save_traces)  # fmt: skip
    cells = res.cells.set_index(["cell", "condition"])
    rows: list[dict[str, Any]] = []
    for cell in grid_cells(axes):
        key = cell_key(cell)
        say(f"interface study for {key}")
        acc = 100 * _interface_accuracy(cell_preset(start, cell), interface_targets, seed)
        rnd = 100 * float(cells["converged"].loc[(key, "random")])
        cov = 100 * float(cells["converged"].loc[(key, "coverage")])
        row: dict[str, Any] = dict(cell)
        row.update(
            {
                "cell": key,
                "random_converged_pp": rnd,
                "coverage_converged_pp": cov,
                "interface_accuracy_pp": acc,
                "residual_random_pp": rnd - FIT_TARGETS_PP["random"],
                "residual_coverage_pp": cov - FIT_TARGETS_PP["coverage"],
                "objective_pp2": fit_objective(rnd, cov, acc),
            }
        )
        rows.append(row)
    table = pd.DataFrame(rows).sort_values("objective_pp2", kind="stable").reset_index(drop=True)
    atomic_write(Path(out) / "fit.csv", lambda p: table.to_csv(p, index=False))
    say(f"fit of {len(rows)} cells in {time.perf_counter() - t0:.0f} s")
    return table
