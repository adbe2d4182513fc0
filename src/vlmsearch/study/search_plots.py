"""Figure of the search study in the style of the paper's Fig. 3.

Top: outcome breakdown per condition (correct / declared a distractor /
timed out with the target seen / timed out without seeing it). Bottom: mean
time to resolution with 95 % bootstrap CI, non-converged trials counted at
T_max. Plotting lives here only (side effects at the edges).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from vlmsearch.study.store import atomic_write

__all__ = ["plot_search_outcomes"]

_COLORS = {
    "correct": "#2e7d32",
    "declared_distractor": "#c62828",
    "timeout_target_seen": "#f9a825",
    "timeout_target_unseen": "#9e9e9e",
}
_LABELS = {
    "correct": "correct",
    "declared_distractor": "declared a distractor",
    "timeout_target_seen": "timeout, target seen",
    "timeout_target_unseen": "timeout, target unseen",
}


def plot_search_outcomes(summary: pd.DataFrame, path: Path, *, t_max: int) -> None:
    # a bare Figure on the Agg canvas: the user's pyplot backend and state stay untouched
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    labels = list(summary["label"])
    x = range(len(labels))
    fig = Figure(figsize=(max(7.0, 1.15 * len(labels)), 7.5))
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    bottom_acc = [0.0] * len(labels)
    for fc, color in _COLORS.items():
        vals = list(100 * summary[f"rate_{fc}"])
        top.bar(x, vals, bottom=bottom_acc, color=color, label=_LABELS[fc], width=0.7)
        bottom_acc = [a + b for a, b in zip(bottom_acc, vals, strict=True)]
    for i, (c, cv) in enumerate(
        zip(summary["correct_rate"], summary["converged_rate"], strict=True)
    ):
        top.text(
            i,
            101,
            f"{100 * cv:.0f}% conv.\n{100 * c:.0f}% corr.",
            ha="center",
            va="bottom",
            fontsize=8,
        )
    top.set_ylim(0, 118)
    top.set_ylabel("trials (%)")
    n = int(summary["n_trials"].max()) if len(summary) else 0
    top.set_title(f"Search-and-identify outcomes ({n} paired trials per condition)")
    top.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=4, fontsize=8, frameon=False)
    mean = summary["mean_time"].to_numpy()
    err = [mean - summary["time_ci_low"].to_numpy(), summary["time_ci_high"].to_numpy() - mean]
    bottom.bar(x, mean, yerr=err, capsize=4, color="#1565c0", width=0.7)
    bottom.axhline(t_max, color="k", ls="--", lw=0.8)
    bottom.text(len(labels) - 0.5, t_max, f"T_max = {t_max}", ha="right", va="bottom", fontsize=8)
    bottom.set_ylabel("time to resolution (steps)")
    bottom.set_title("Mean time to resolution, 95 % bootstrap CI (non-converged counted at T_max)")
    bottom.set_xticks(list(x))
    bottom.set_xticklabels(labels, rotation=20, ha="right")
    bottom.set_ylim(0, t_max * 1.12)
    fig.tight_layout()
    atomic_write(Path(path), lambda p: fig.savefig(p, dpi=130, format="png"))
