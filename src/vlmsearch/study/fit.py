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

**The query policy** (`FIT_QUERY_GRID`, issue 30) is one more fitted parameter, fitted on one
number only: the paper's Spatial-EIG VLM queries per trial (16.2, `FIT_QUERY_TARGET`). Every
grid cell runs once per policy value, Spatial-EIG beside the two baselines on the same
paired seeds; within a cell the policy whose Spatial-EIG mean query count lies closest to
16.2 is chosen (ties: the earlier value), and the cell's objective is the one above, read
from Random and Coverage *under that policy* (a policy that asks less may slow the
baselines too). No other EIG number enters the fit: Spatial-EIG's convergence, correctness
and candidates, every other weighting and every other query count stay predictions.
`queries.csv` holds every cell × policy; ``query_grid=None`` is the three-parameter fit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.config import Preset, apply_overrides
from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.engine import cell_key, cell_preset
from vlmsearch.study.sweep import GridAxis, grid_cells, run_sweep
from vlmsearch.util import atomic_write

__all__ = [
    "FIT_FIXED",
    "FIT_GRID",
    "FIT_QUERY_GRID",
    "FIT_QUERY_TARGET",
    "FIT_TARGETS_PP",
    "choose_query_policy",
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

#: The query policy's values tried (`search.query_policy`): the paper's rule and `decisive`
#: thresholds (docs/querying.md) — the fit's fourth parameter, fitted on `FIT_QUERY_TARGET`.
FIT_QUERY_GRID = (
    "search.query_policy=every,decisive:tau=0.00001,decisive:tau=0.0001,decisive:tau=0.001"
)

#: The paper's Spatial-EIG VLM queries per trial (§V-B), the only target of the query policy.
FIT_QUERY_TARGET = 16.2

#: The condition whose query count the policy is fitted on (α = 1, β = 0).
_QUERY_CONDITION = "eig:alpha=1:beta=0"

#: The baseline numbers fitted, in percent.
FIT_TARGETS_PP: dict[str, Any] = {"random": 20.0, "coverage": 72.7, "interface_band": (89.0, 93.0)}


def fit_objective(random_pp: float, coverage_pp: float, accuracy_pp: float) -> float:
    """Sum of squared residuals (pp²) against `FIT_TARGETS_PP` (see the module docstring)."""
    lo, hi = FIT_TARGETS_PP["interface_band"]
    band = 0.0 if lo <= accuracy_pp <= hi else min(abs(accuracy_pp - lo), abs(accuracy_pp - hi))
    r = random_pp - FIT_TARGETS_PP["random"]
    c = coverage_pp - FIT_TARGETS_PP["coverage"]
    return float(r * r + c * c + band * band)


def choose_query_policy(
    queries: Sequence[tuple[str, float]], target: float = FIT_QUERY_TARGET
) -> str:
    """The policy (of ``(policy, mean Spatial-EIG queries)`` in grid order) whose query count
    lies closest to `target`; ties go to the earlier one."""
    if not queries:
        raise ValueError("no query policy to choose from")
    best = min(range(len(queries)), key=lambda i: (abs(queries[i][1] - target), i))
    return queries[best][0]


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
        world_engine=preset.world.engine,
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
    query_grid: str | None = FIT_QUERY_GRID,
    trials: int = 40,
    interface_targets: int = 500,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    on_stage: Callable[[str], None] | None = None,
    executor: str = "local",
    concurrency: int = 1,
    save_traces: bool = False,
    yes: bool = False,
) -> pd.DataFrame:
    """Run the fit (module docstring); write ``fit.csv`` ranked by the objective and return it.

    `query_grid`: ``search.query_policy=V1,V2,...``, the query policy's values (None: not
    fitted, the base preset's policy throughout, and no Spatial-EIG runs). `yes`: run the
    sweep even past `sweep.MAX_RUNS_WITHOUT_CONFIRMATION` trials (the default fit runs
    8640; ``--trials 50`` would be 10 800).
    """
    from vlmsearch.study.sweep import parse_grid

    t0 = time.perf_counter()
    say = on_stage or (lambda _line: None)
    start = apply_overrides(base, list(fixed))
    axes: tuple[GridAxis, ...] = parse_grid(list(grid))
    qaxis: GridAxis | None = None
    if query_grid is not None:
        (qaxis,) = parse_grid([query_grid])
        if qaxis.key != "search.query_policy" or qaxis.key in {a.key for a in axes}:
            raise ConfigError(
                f"the fit's query grid varies search.query_policy only, got {query_grid!r}"
            )
    conds = parse_conditions("random,coverage" if qaxis is None else
                             f"{_QUERY_CONDITION},random,coverage")  # fmt: skip
    spatial = conds[0].key if qaxis is not None else None
    # the VLM is `base`'s backend section here and in `_interface_accuracy`; executor,
    # concurrency and traces are the sweep's (OUT/sweep)
    sweep_axes = axes if qaxis is None else (*axes, qaxis)
    res = run_sweep(start, sweep_axes, conds, Path(out) / "sweep", trials=trials, seed=seed,
                    executor=executor, workers=workers, progress=progress, on_stage=say,
                    concurrency=concurrency, save_traces=save_traces, yes=yes)  # fmt: skip
    cells = res.cells.set_index(["cell", "condition"])
    rows: list[dict[str, Any]] = []
    qrows: list[dict[str, Any]] = []
    for cell in grid_cells(axes):
        chosen: dict[str, Any] = {}
        key = cell_key(cell)
        if qaxis is not None and spatial is not None:
            counts = []
            for value in qaxis.values:
                qkey = cell_key((*cell, (qaxis.key, value)))
                q = float(cells["mean_vlm_queries"].loc[(qkey, spatial)])
                counts.append((value, q))
                qrows.append({**dict(cell), "cell": cell_key(cell), "query_policy": value,
                              "spatial_eig_queries": q,
                              "spatial_eig_converged_pp":
                                  100 * float(cells["converged"].loc[(qkey, spatial)]),
                              "residual_queries": q - FIT_QUERY_TARGET})  # fmt: skip
            value = choose_query_policy(counts)
            q = dict(counts)[value]
            key = cell_key((*cell, (qaxis.key, value)))
            chosen = {"query_policy": value, "spatial_eig_queries": q,
                      "residual_queries": q - FIT_QUERY_TARGET}  # fmt: skip
        say(f"interface study for {cell_key(cell)}")
        acc = 100 * _interface_accuracy(cell_preset(start, cell), interface_targets, seed)
        rnd = 100 * float(cells["converged"].loc[(key, "random")])
        cov = 100 * float(cells["converged"].loc[(key, "coverage")])
        row: dict[str, Any] = dict(cell)
        row.update(
            {
                "cell": cell_key(cell),
                **chosen,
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
    if qrows:
        qtable = pd.DataFrame(qrows)
        atomic_write(Path(out) / "queries.csv", lambda p: qtable.to_csv(p, index=False))
    atomic_write(Path(out) / "fit.csv", lambda p: table.to_csv(p, index=False))
    say(f"fit of {len(rows)} cells in {time.perf_counter() - t0:.0f} s")
    return table
