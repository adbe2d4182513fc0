"""Heatmaps of a sweep: one figure per metric, grid cells × conditions, values written in.

Rows are the grid cells (every combination of the swept values), columns the conditions;
each tile shows the metric and, for rates, its 95 % Wilson interval. One IEEE column wide
(two for more than two conditions), as PNG, PDF and SVG (`study.figures`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.study.figures import (
    DOUBLE_COLUMN_IN,
    SINGLE_COLUMN_IN,
    new_figure,
    save_figure,
    style,
)

__all__ = ["SWEEP_METRICS", "plot_sweep"]

#: (column, title, is a rate) of every heatmap `plot_sweep` writes.
SWEEP_METRICS = (
    ("converged", "converged", True),
    ("correct", "correct", True),
    ("accuracy_among_converged", "accuracy among converged", True),
    ("mean_time", "mean time to resolution (steps; restricted at T_max)", False),
    ("mean_candidates_discovered", "candidates discovered", False),
    ("mean_vlm_queries", "VLM queries", False),
)


def plot_sweep(cells: pd.DataFrame, axes: Sequence[object], out: Path) -> list[Path]:
    """Write ``heatmap_<metric>.png`` (and .pdf, .svg) for each of `SWEEP_METRICS`; return them."""
    rows = list(dict.fromkeys(cells["cell"]))
    conds = list(dict.fromkeys(cells["condition"]))
    labels = dict(zip(cells["condition"], cells["label"], strict=False))
    written = []
    for col, title, is_rate in SWEEP_METRICS:
        grid = np.full((len(rows), len(conds)), np.nan)
        lo = np.full_like(grid, np.nan)
        hi = np.full_like(grid, np.nan)
        for _, r in cells.iterrows():
            i, j = rows.index(r["cell"]), conds.index(r["condition"])
            grid[i, j] = r[col]
            if is_rate:
                lo[i, j], hi[i, j] = r[f"{col}_ci_low"], r[f"{col}_ci_high"]
        width = SINGLE_COLUMN_IN if len(conds) <= 2 else DOUBLE_COLUMN_IN
        with style():
            fig = new_figure(width, 1.2 + 0.42 * len(rows))
            _heatmap(fig, grid, lo, hi, is_rate, rows, [labels.get(c, c) for c in conds], title)
            path = Path(out) / f"heatmap_{col}.png"
            save_figure(fig, path)
        written.append(path)
    return written


def _heatmap(
    fig: Any,
    grid: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    is_rate: bool,
    rows: Sequence[str],
    cond_labels: Sequence[str],
    title: str,
) -> None:
    ax = fig.add_subplot(1, 1, 1)
    vmin, vmax = (0.0, 1.0) if is_rate else (np.nanmin(grid), np.nanmax(grid))
    im = ax.imshow(grid, aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax)
    for i in range(len(rows)):
        for j in range(len(cond_labels)):
            v = grid[i, j]
            if np.isnan(v):
                continue
            text = (
                f"{100 * v:.0f}%\n[{100 * lo[i, j]:.0f}, {100 * hi[i, j]:.0f}]"
                if is_rate
                else f"{v:.1f}"
            )
            dark = (v - vmin) / ((vmax - vmin) or 1.0) > 0.6
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="black" if dark else "white")  # fmt: skip
    ax.set_xticks(range(len(cond_labels)), list(cond_labels), rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [r.replace(";", "\n") for r in rows])
    ax.set_title(title)
    fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
