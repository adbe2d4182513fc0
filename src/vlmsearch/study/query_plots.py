"""Figure of the query-policy study: VLM queries against correct rate, per policy and weighting.

One point per (EIG weighting, query policy) — x the mean VLM queries per trial (95 %
bootstrap bars), y the correct-declaration rate (95 % Wilson bars) — the points of one
weighting joined in order of queries. 7.16 in wide, as PNG, PDF and SVG (`study.figures`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.study.figures import DOUBLE_COLUMN_IN, new_figure, save_figure, style

__all__ = ["plot_query_frontier"]

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h", "<", ">", "p")
_COLORS = ("#1565c0", "#2e7d32", "#f9a825", "#c62828", "#6a1b9a", "#00838f", "#5d4037")


def plot_query_frontier(summary: pd.DataFrame, path: Path) -> None:
    """Write the frontier figure of a `study.query_study.summarize_query_study` table."""
    with style():
        fig = new_figure(DOUBLE_COLUMN_IN, 3.6)
        _draw(fig, summary)
        save_figure(fig, path)


def _draw(fig: Any, summary: pd.DataFrame) -> None:
    ax = fig.add_subplot(1, 1, 1)
    policies = list(dict.fromkeys(summary["policy_spec"]))
    marker = {p: _MARKERS[i % len(_MARKERS)] for i, p in enumerate(policies)}
    for i, (_, rows) in enumerate(summary.groupby("condition", sort=False)):
        color = _COLORS[i % len(_COLORS)]
        line = rows.sort_values("queries_mean")  # the weighting's points, fewest queries first
        ax.plot(line["queries_mean"], 100 * line["correct_rate"], color=color, lw=0.8, alpha=0.5)
        for _, r in rows.iterrows():
            ax.errorbar(
                r["queries_mean"],
                100 * r["correct_rate"],
                xerr=[[r["queries_mean"] - r["queries_lo"]], [r["queries_hi"] - r["queries_mean"]]],
                yerr=[
                    [100 * (r["correct_rate"] - r["correct_lo"])],
                    [100 * (r["correct_hi"] - r["correct_rate"])],
                ],
                fmt=marker[r["policy_spec"]],
                color=color,
                ms=4,
                capsize=2,
                elinewidth=0.6,
            )
        ax.plot([], [], color=color, lw=2, label=str(rows["label"].iloc[0]))
    for p in policies:
        ax.plot([], [], marker[p], color="k", ls="none", label=p)
    n = int(summary["n"].max()) if len(summary) else 0
    ax.set_xlabel("VLM queries per trial (mean, 95 % bootstrap)")
    ax.set_ylabel("correct declarations (%, 95 % Wilson)")
    ax.set_title(f"Query policies: queries against correct rate ({n} paired trials)")
    ax.set_ylim(0, 105)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
