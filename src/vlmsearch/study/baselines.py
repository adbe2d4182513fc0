"""The side-by-side study: baselines from the field beside the five EIG weightings.

Conditions (docs/baselines.md): the paper's Random and Coverage, the VLFM-style `frontier`,
`greedy`, pomdp-py `pouct` at wall-clock budgets of 10, 100 and 1000 ms per step and at a
fixed 300 simulations per step (optional extra ``pomdp``) and the five EIG weightings — all
on the same preset and paired seeds: trial i uses seed + i in every condition, so the first
n trials of every group share their worlds. The study runs in groups (`BaselineGroup`), each
a cell of one resumable study with its tables in its own sub-folder, so the costly POUCT
budgets can run on fewer seeds than the rest (stated in the table: ``n``). `baseline_table`
reads all trials together:

* outcomes — converged and correct rates (eq. 18 fired; the declared cell is the target);
* time to resolution — mean steps with non-converged trials at T_max, 95 % bootstrap CI;
* VLM queries per trial, and plan time per step (median over trials of each trial's median);
* paired with the reference (Balanced EIG, α = β = 0.5) on the seeds both ran: the
  difference in correct rate (with the exact McNemar p-value) and in mean time
  (condition − reference).

A wall-clock budget depends on the machine and its load: the plan-time column says what a
budget actually cost, and ``pouct:num_sims=N`` is the reproducible alternative.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition, parse_conditions
from vlmsearch.study.engine import StudySpec, run_study
from vlmsearch.study.stats import bootstrap_mean_ci, mcnemar_exact, time_to_resolution
from vlmsearch.util import atomic_write, atomic_write_text

__all__ = [
    "FIELD_SPECS",
    "POUCT_SIMS_SPECS",
    "POUCT_SLOW_SPECS",
    "POUCT_SPECS",
    "REFERENCE",
    "BaselineGroup",
    "baseline_spec",
    "baseline_table",
    "default_groups",
    "plot_baselines",
    "report_section",
    "run_baseline_study",
    "table_lines",
]

FIELD_SPECS: tuple[str, ...] = (
    "random",
    "coverage",
    "frontier",
    "greedy",
    "eig:alpha=1:beta=0",
    "eig:alpha=0.75:beta=0.25",
    "eig:alpha=0.5:beta=0.5",
    "eig:alpha=0.25:beta=0.75",
    "eig:alpha=0:beta=1",
)
POUCT_SPECS: tuple[str, ...] = ("pouct:budget_ms=10", "pouct:budget_ms=100")
POUCT_SLOW_SPECS: tuple[str, ...] = ("pouct:budget_ms=1000",)
#: The reproducible companion: a fixed number of simulations (≈ what 100 ms buys on an idle
#: core, benchmarks/README.md), independent of the machine's load.
POUCT_SIMS_SPECS: tuple[str, ...] = ("pouct:num_sims=300",)
#: The condition every other is paired with.
REFERENCE = "eig-0.5-0.5"


@dataclass(frozen=True)
class BaselineGroup:
    """Conditions run together on trials 0..trials−1 (seed + i), in sub-folder `name`."""

    name: str
    specs: tuple[str, ...]
    trials: int

    def conditions(self) -> tuple[Condition, ...]:
        return parse_conditions(",".join(self.specs))


def default_groups(
    trials: int = 40, pouct_trials: int = 20, slow_trials: int = 8, *, pouct: bool = True
) -> tuple[BaselineGroup, ...]:
    """The study of docs/baselines.md: every cheap planner on `trials` seeds, POUCT at 10 and
    100 ms on `pouct_trials`, POUCT at 1 s and at 300 simulations per step on `slow_trials`
    (`pouct=False`: no POUCT)."""
    for n, what in ((trials, "trials"), (pouct_trials, "POUCT trials"), (slow_trials, "trials")):
        if int(n) != n or n < 1:
            raise ConfigError(f"baseline study {what} must be >= 1, got {n!r}")
    groups = [BaselineGroup("field", FIELD_SPECS, int(trials))]
    if pouct:
        groups.append(BaselineGroup("pouct", POUCT_SPECS, int(pouct_trials)))
        groups.append(BaselineGroup("pouct-1s", POUCT_SLOW_SPECS, int(slow_trials)))
        groups.append(BaselineGroup("pouct-sims", POUCT_SIMS_SPECS, int(slow_trials)))
    return tuple(groups)


@dataclass
class BaselineResult:
    out_dir: Path
    trials: pd.DataFrame
    table: pd.DataFrame


def run_baseline_study(
    preset: Preset,
    out_dir: Path,
    groups: Sequence[BaselineGroup],
    *,
    seed: int = 0,
    backend: BackendSpec | None = None,
    calibration: dict[str, Any] | None = None,
    calibration_path: str | None = None,
    executor: str = "local",
    workers: int | None = None,
    progress: bool = True,
    concurrency: int = 1,
    save_traces: bool = False,
) -> BaselineResult:
    """Run (or resume) every group, then write baselines.csv and baselines.png in `out_dir`.

    One study of the engine (`study.engine.run_study`, resumable from ``trials.jsonl``): a
    cell per group with its own planners and trials; each group's search-study tables go
    to its sub-folder. Every condition is parsed (a bad spec or a missing extra raises)
    before any file is written. `calibration` is the observation model as a dict
    (`run_search_study`): the paper's study (`vlmsearch reproduce`) uses its own calibration.json.
    """
    from vlmsearch.study.search_study import plot_tables, write_tables

    spec = baseline_spec(preset, groups, seed=seed, backend=backend, calibration=calibration,
                         calibration_path=calibration_path)  # fmt: skip
    parsed = {g.name: g.conditions() for g in groups}
    t_max = preset.search.t_max

    def tables(out: Path, records: list[dict[str, Any]]) -> dict[str, tuple[Any, Any]]:
        """Each group's search-study tables in its sub-folder."""
        return {
            name: write_tables(out / name, [r for r in records if r["cell"] == name], conds, t_max)
            for name, conds in parsed.items()
        }

    run = run_study(spec, out_dir, tables, executor=executor, workers=workers,
                    concurrency=concurrency, save_traces=save_traces,
                    progress=progress, desc="baseline study")  # fmt: skip
    out, labels = run.out_dir, {c.key: c.label for conds in parsed.values() for c in conds}
    for name, (df, summary) in run.tables.items():
        plot_tables(out / name, df, summary, parsed[name], t_max)
    trials = pd.concat([df for df, _ in run.tables.values()], ignore_index=True)
    table = baseline_table(trials, labels, t_max)
    atomic_write_text(out / "baselines.csv", table.to_csv(index=False))
    plot_baselines(table, out / "baselines.png", t_max=t_max)
    return BaselineResult(out, trials, table)


def baseline_spec(
    preset: Preset,
    groups: Sequence[BaselineGroup],
    *,
    seed: int = 0,
    backend: BackendSpec | None = None,
    calibration: dict[str, Any] | None = None,
    calibration_path: str | None = None,
) -> StudySpec:
    """The baseline study as data: one cell per group, with the group's planners and trials."""
    if not groups:
        raise ConfigError("the baseline study needs at least one group")
    parsed = [g.conditions() for g in groups]
    every = tuple({c.key: c for conds in parsed for c in conds}.values())
    backend = (backend or BackendSpec()).for_preset(preset)
    return StudySpec(
        kind="baselines",
        preset=preset,
        conditions=every,
        cells=tuple(() for _ in groups),
        names=tuple(g.name for g in groups),
        cell_conditions=tuple(tuple(c.key for c in conds) for conds in parsed),
        cell_trials=tuple(g.trials for g in groups),
        trials=max(g.trials for g in groups),
        seed=seed,
        backend=backend,
        calibration=calibration,
        record={
            "groups": [dataclasses.asdict(g) for g in groups],
            "seed": seed,
            "interface": preset.search.interface,
            "backend": backend.to_dict(),
            "calibration_path": calibration_path,
            "calibration": calibration,
        },
        unkeyed=("calibration_path",),
    )


def _time(d: pd.DataFrame, t_max: int) -> np.ndarray:
    return time_to_resolution(d["steps"], d["converged"].astype(bool), t_max)


def baseline_table(
    trials: pd.DataFrame, labels: dict[str, str], t_max: int, *, reference: str = REFERENCE
) -> pd.DataFrame:
    """One row per condition, in the order of `labels` (see the module docstring)."""
    rng = np.random.default_rng(0)
    ref = trials[trials["condition"] == reference].set_index("trial")
    rows = []
    for key, label in labels.items():
        d = trials[trials["condition"] == key]
        if not len(d):
            continue
        steps = _time(d, t_max)
        lo, hi = bootstrap_mean_ci(steps, rng)
        row: dict[str, Any] = {
            "condition": key,
            "label": label,
            "n": len(d),
            "converged_rate": d["converged"].astype(bool).mean(),
            "correct_rate": d["correct"].astype(bool).mean(),
            "mean_time": steps.mean(),
            "time_ci_low": lo,
            "time_ci_high": hi,
            "mean_vlm_queries": d["vlm_queries"].mean(),
            "plan_ms_per_step": d["plan_ms_median"].median(),
        }
        both = d.set_index("trial").index.intersection(ref.index)
        if key != reference and len(both) and len(ref):
            mine = d.set_index("trial").loc[both]
            theirs = ref.loc[both]
            row["paired_n"] = len(both)
            row["d_correct_vs_ref"] = (
                mine["correct"].astype(bool).mean() - theirs["correct"].astype(bool).mean()
            )
            row["d_time_vs_ref"] = float(np.mean(_time(mine, t_max) - _time(theirs, t_max)))
            row["p_correct_vs_ref"] = mcnemar_exact(
                mine["correct"].astype(bool).to_numpy(), theirs["correct"].astype(bool).to_numpy()
            ).p
        rows.append(row)
    return pd.DataFrame(rows)


def _pct(x: float) -> str:
    return "—" if pd.isna(x) else f"{100 * x:.0f} %"


def table_lines(table: pd.DataFrame) -> list[str]:
    """The Markdown table of docs/baselines.md and report.md."""
    lines = [
        "| condition | n | converged | correct | time to resolution [95 % CI] | VLM queries "
        "| plan ms / step | Δ correct vs Balanced (paired n; McNemar p) | Δ time vs Balanced |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        paired = r.get("paired_n")
        if paired is None or pd.isna(paired):
            dc = dt = "reference" if r["condition"] == REFERENCE else "—"
        else:
            p = r["p_correct_vs_ref"]
            dc = f"{100 * r['d_correct_vs_ref']:+.0f} pts ({int(paired)}; p = {p:.2f})"
            dt = f"{r['d_time_vs_ref']:+.0f}"
        lines.append(
            f"| {r['label']} | {int(r['n'])} | {_pct(r['converged_rate'])} "
            f"| {_pct(r['correct_rate'])} "
            f"| {r['mean_time']:.0f} [{r['time_ci_low']:.0f}, {r['time_ci_high']:.0f}] "
            f"| {r['mean_vlm_queries']:.1f} | {r['plan_ms_per_step']:.2f} | {dc} | {dt} |"
        )
    return lines


def plot_baselines(table: pd.DataFrame, path: Path, *, t_max: int) -> None:
    """Correct rate, time to resolution and plan time per step, one bar per condition."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    labels = [f"{lab}\n(n={n})" for lab, n in zip(table["label"], table["n"], strict=True)]
    x = np.arange(len(labels))
    colors = [
        "#6a1b9a" if c.startswith("pouct") else "#1565c0" if c.startswith("eig") else "#757575"
        for c in table["condition"]
    ]
    fig = Figure(figsize=(max(8.0, 0.95 * len(labels)), 9.0))
    FigureCanvasAgg(fig)
    top, mid, bottom = fig.subplots(3, 1, sharex=True)
    top.bar(x, 100 * table["correct_rate"], color=colors, width=0.7)
    top.set_ylabel("correct (%)")
    top.set_ylim(0, 105)
    top.set_title("Baselines from the field beside EIG (paired seeds; grey field, purple POUCT)")
    mean = table["mean_time"].to_numpy()
    err = [mean - table["time_ci_low"].to_numpy(), table["time_ci_high"].to_numpy() - mean]
    mid.bar(x, mean, yerr=err, capsize=3, color=colors, width=0.7)
    mid.axhline(t_max, color="k", ls="--", lw=0.8)
    mid.set_ylabel("time to resolution\n(steps; timeouts at T_max)")
    mid.set_ylim(0, t_max * 1.1)
    bottom.bar(x, table["plan_ms_per_step"].clip(lower=1e-3), color=colors, width=0.7)
    bottom.set_yscale("log")
    bottom.set_ylabel("plan time per step (ms)")
    bottom.set_xticks(list(x))
    bottom.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    atomic_write(Path(path), lambda p: fig.savefig(p, dpi=120, format="png"))


def report_section(report_dir: Path) -> list[str]:
    """The optional report.md section: on when the ``pomdp`` extra is installed and a
    baseline study sits in REPORT_DIR/baselines (`vlmsearch study baselines --out ...`)."""
    from vlmsearch.planning.pouct import pomdp_available

    csv = Path(report_dir) / "baselines" / "baselines.csv"
    if not pomdp_available() or not csv.is_file():
        return []
    table = pd.read_csv(csv)
    lines = ["## Baselines from the field beside EIG (docs/baselines.md)", ""]
    lines += table_lines(table)
    lines.append("")
    if (csv.parent / "baselines.png").is_file():
        lines += ["![baselines](baselines/baselines.png)", ""]
    return lines
