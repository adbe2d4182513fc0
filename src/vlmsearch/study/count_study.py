"""The candidate-count study: true N × what the agent is told (docs/unknown_count.md).

``vlmsearch study count`` is a `study.sweep` over two axes — ``world.n_candidates`` (the
true N, default 6, 10, 14) and ``search.candidate_count`` (``known``, ``assumed:10``,
``unknown``) — for one planner (default the balanced ``eig:alpha=0.5:beta=0.5``) on paired
seeds: trial i uses environment seed ``seed + i`` in every cell, so the same worlds are
searched by every mode. The embedded VLM's observation model is calibrated once (the
count changes nothing a calibration sees: targets, blur, images) and shared by every cell.

Besides the sweep's trials.csv / cells.csv it writes ``count_study.png`` (converged,
correct, accuracy among converged and time to resolution per cell, 95 % Wilson intervals)
and ``report.md``: the table, with the wrong declarations split into those made while the
target was never seen (an undiscovered-target error) and those against a seen target.
Resumable like every sweep.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition, parse_condition
from vlmsearch.study.sweep import GridAxis, SweepResult, run_sweep
from vlmsearch.util import atomic_write

__all__ = [
    "COUNT_MODES",
    "COUNT_TRUTHS",
    "count_axes",
    "count_report",
    "plot_count_study",
    "run_count_study",
]

COUNT_TRUTHS: tuple[int, ...] = (6, 10, 14)
COUNT_MODES: tuple[str, ...] = ("known", "assumed:10", "unknown")

_METRICS = (
    ("converged", "converged", True),
    ("correct", "correct", True),
    ("accuracy_among_converged", "accuracy among converged", True),
    ("mean_time", "time to resolution (steps; T_max if not)", False),
)


def count_axes(truths: Sequence[int], modes: Sequence[str]) -> tuple[GridAxis, GridAxis]:
    """The sweep's two axes: true N, then the agent's ``candidate_count``."""
    if not truths or not modes:
        raise ConfigError("the count study needs at least one true N and one mode")
    if len(set(truths)) != len(truths) or len(set(modes)) != len(modes):
        raise ConfigError("the count study's N values and modes must not repeat")
    return (
        GridAxis("world.n_candidates", tuple(str(int(n)) for n in truths)),
        GridAxis("search.candidate_count", tuple(str(m) for m in modes)),
    )


def run_count_study(
    base: Preset,
    out_dir: Path,
    *,
    truths: Sequence[int] = COUNT_TRUTHS,
    modes: Sequence[str] = COUNT_MODES,
    condition: str = "eig:alpha=0.5:beta=0.5",
    trials: int | None = None,
    seed: int = 0,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    calibration_targets: int = 500,
    executor: str = "local",
    workers: int | None = None,
    progress: bool = True,
    on_stage: Callable[[str], None] | None = None,
    concurrency: int = 1,
    save_traces: bool = False,
) -> SweepResult:
    """Run (or resume) the study; bad N values, modes or priors fail before any file.

    `concurrency` and `save_traces` as in every study (`study.engine.run_study`)."""
    axes = count_axes(truths, modes)
    cond: Condition = parse_condition(condition)
    out = Path(out_dir)
    backend = backend or BackendSpec()
    iface = interface or base.search.interface
    from vlmsearch.study.executors import make_executor

    make_executor(executor, workers=workers)
    res = run_sweep(
        base,
        axes,
        [cond],
        out,
        trials=trials,
        seed=seed,
        interface=iface,
        backend=backend,
        calibrate=True,
        calibration_targets=calibration_targets,
        executor=executor,
        workers=workers,
        progress=progress,
        plot=False,
        on_stage=on_stage,
        share_calibration=True,  # fitted inside the sweep's lock, after its checks
        concurrency=concurrency,
        save_traces=save_traces,
    )
    if len(res.cells):
        plot_count_study(res.cells, out / "count_study.png")
        text = count_report(res.cells, res.trials, base, cond)
        atomic_write(out / "report.md", lambda p: p.write_text(text, encoding="utf-8"))
    return res


def _wrong_split(trials: pd.DataFrame) -> pd.DataFrame:
    """Per cell: wrong declarations with the target never seen / with it seen."""
    d = trials.assign(
        wrong=trials["converged"].astype(bool) & ~trials["correct"].astype(bool),
        seen=trials["target_seen"].astype(bool),
    )
    g = d.groupby("cell", sort=False)
    return pd.DataFrame(
        {
            "wrong_target_unseen": g.apply(lambda x: float((x["wrong"] & ~x["seen"]).mean())),
            "wrong_target_seen": g.apply(lambda x: float((x["wrong"] & x["seen"]).mean())),
        }
    )


def count_report(cells: pd.DataFrame, trials: pd.DataFrame, base: Preset, cond: Condition) -> str:
    """report.md: one row per true N × mode (rates with 95 % Wilson intervals)."""
    split = _wrong_split(trials)
    n = int(cells["n"].max())
    lines = [
        "# Candidate-count study",
        "",
        f"- **preset**: {base.name} ({base.world.width}x{base.world.height}, "
        f"H={base.search.horizon}, η={base.search.eta}, T_max={base.search.t_max})",
        f"- **planner**: {cond.label}; **count prior** under `unknown`: "
        f"`{base.search.count_prior}`",
        f"- **trials per cell**: {n} (paired seeds: the same worlds in every mode)",
        "",
        "| true N | told | converged | correct | accuracy among converged | mean time | "
        "wrong, target unseen | wrong, target seen | discovered |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def rate(r: Any, col: str) -> str:
        return f"{r[col]:.2f} [{r[col + '_ci_low']:.2f}, {r[col + '_ci_high']:.2f}]"

    for _, r in cells.iterrows():
        s = split.loc[r["cell"]]
        acc = (
            "—" if np.isnan(r["accuracy_among_converged"]) else rate(r, "accuracy_among_converged")
        )
        lines.append(
            f"| {r['world.n_candidates']} | {r['search.candidate_count']} | "
            f"{rate(r, 'converged')} | {rate(r, 'correct')} | {acc} | {r['mean_time']:.0f} | "
            f"{s['wrong_target_unseen']:.2f} | {s['wrong_target_seen']:.2f} | "
            f"{r['mean_candidates_discovered']:.1f} |"
        )
    lines += [
        "",
        "Mean time counts a non-converged trial at T_max. A wrong declaration with the target "
        "unseen is a commitment while the target was still undiscovered.",
        "",
        "![count study](count_study.png)",
        "",
    ]
    return "\n".join(lines)


def plot_count_study(cells: pd.DataFrame, path: Path) -> Path:
    """Four panels (the `_METRICS`), grouped bars: true N on x, one bar per mode."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    truths = list(dict.fromkeys(cells["world.n_candidates"]))
    modes = list(dict.fromkeys(cells["search.candidate_count"]))
    fig = Figure(figsize=(12.5, 3.2), dpi=130)
    FigureCanvasAgg(fig)
    width = 0.8 / len(modes)
    x = np.arange(len(truths))
    for k, (col, title, is_rate) in enumerate(_METRICS):
        ax = fig.add_subplot(1, len(_METRICS), k + 1)
        for j, mode in enumerate(modes):
            sub = cells[cells["search.candidate_count"] == mode].set_index("world.n_candidates")
            sub = sub.reindex(truths)
            v = sub[col].to_numpy(dtype=float)
            err = None
            if is_rate:
                lo = v - sub[f"{col}_ci_low"].to_numpy(dtype=float)
                hi = sub[f"{col}_ci_high"].to_numpy(dtype=float) - v
                err = np.nan_to_num(np.vstack([lo, hi]))
            ax.bar(
                x + (j - (len(modes) - 1) / 2) * width,
                np.nan_to_num(v),
                width,
                yerr=err,
                capsize=2,
                label=mode,
            )
        ax.set_xticks(x, [f"N={t}" for t in truths])
        ax.set_title(title, fontsize=9)
        if is_rate:
            ax.set_ylim(0, 1.05)
        if k == 0:
            ax.legend(fontsize=7, title="told", title_fontsize=7, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: fig.savefig(p, format="png"))
    return path
