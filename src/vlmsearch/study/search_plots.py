"""Figures of the search study (the paper's Fig. 3 and two more), at IEEE column sizes.

`plot_search_outcomes` (7.16 in): (a) the outcome breakdown per condition with Wilson
95 % intervals on the converged and correct rates, (b) the restricted mean time to
resolution at T_max with its interval, (c) the Kaplan–Meier curves (share of trials
still unresolved against steps; non-converged trials censored at T_max).
`plot_beta_trend` (3.5 in): candidates discovered, VLM queries and restricted mean time
against the EIG weighting's β share, with 95 % intervals and the baselines for reference.
Each writes PNG, PDF and SVG (`study.figures`).
"""

from __future__ import annotations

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

__all__ = ["condition_colors", "plot_beta_trend", "plot_search_outcomes"]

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
_BASELINE_COLORS = {"random": "#6d6d6d", "coverage": "#8d5524"}


def condition_colors(summary: pd.DataFrame) -> dict[str, Any]:
    """A colour per condition: baselines grey/brown, EIG weightings viridis by β share."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    out: dict[str, Any] = {}
    others = iter(("#1f77b4", "#d62728", "#9467bd", "#e377c2", "#17becf"))
    for _, r in summary.iterrows():
        share = r.get("beta_share", float("nan"))
        if r.get("planner") in _BASELINE_COLORS:
            out[r["condition"]] = _BASELINE_COLORS[str(r["planner"])]
        elif isinstance(share, float) and np.isfinite(share):
            out[r["condition"]] = cmap(0.05 + 0.8 * share)
        else:
            out[r["condition"]] = next(others, "#333333")
    return out


def _rate_err(summary: pd.DataFrame, col: str) -> np.ndarray:
    v = 100 * summary[col].to_numpy(float)
    lo, hi = 100 * summary[f"{col}_lo"].to_numpy(float), 100 * summary[f"{col}_hi"].to_numpy(float)
    return np.nan_to_num(np.vstack([v - lo, hi - v]))


def plot_search_outcomes(
    summary: pd.DataFrame, survival: pd.DataFrame, path: Path, *, t_max: int
) -> Any:
    """Write outcomes.png/.pdf/.svg (three panels, see the module docstring); return the Figure."""
    labels = [str(x) for x in summary["label"]]
    x = np.arange(len(labels))
    n = int(summary["n_trials"].max()) if len(summary) else 0
    colors = condition_colors(summary)
    with style():
        fig = new_figure(DOUBLE_COLUMN_IN, 5.0)
        top, bottom = fig.subfigures(2, 1, height_ratios=(1.15, 1.0))
        ax = top.subplots(1, 1)
        acc = np.zeros(len(labels))
        for fc, color in _COLORS.items():
            vals = 100 * summary[f"rate_{fc}"].to_numpy(float)
            ax.bar(x, vals, bottom=acc, color=color, label=_LABELS[fc], width=0.62)
            acc += vals
        conv = 100 * summary["converged_rate"].to_numpy(float)
        corr = 100 * summary["correct_rate"].to_numpy(float)
        ax.errorbar(
            x - 0.12,
            corr,
            yerr=_rate_err(summary, "correct_rate"),
            fmt="none",
            ecolor="black",
            capsize=2,
            elinewidth=0.8,
        )
        ax.errorbar(
            x + 0.12,
            conv,
            yerr=_rate_err(summary, "converged_rate"),
            fmt="none",
            ecolor="#5c0000",
            capsize=2,
            elinewidth=0.8,
        )
        for i in range(len(labels)):
            ax.text(
                x[i],
                101,
                f"conv. {conv[i]:.0f} %\ncorr. {corr[i]:.0f} %",
                ha="center",
                va="bottom",
                fontsize=7,
            )
        ax.set_xticks(x, labels)
        ax.set_ylim(0, 122)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.set_ylabel("trials (%)")
        ax.set_title(
            f"(a) Outcome per condition, {n} paired trials each "
            "(bars: 95 % Wilson intervals; black: correct, dark red: converged)",
            loc="left",
        )
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, frameon=False)
        bt, km = bottom.subplots(1, 2, width_ratios=(1.0, 1.05))
        mean = summary["mean_time"].to_numpy(float)
        err = np.nan_to_num(
            np.vstack(
                [
                    mean - summary["time_ci_low"].to_numpy(float),
                    summary["time_ci_high"].to_numpy(float) - mean,
                ]
            )
        )
        bt.bar(
            x,
            mean,
            yerr=err,
            capsize=2,
            color=[colors[c] for c in summary["condition"]],
            width=0.65,
            error_kw={"elinewidth": 0.8},
        )
        bt.axhline(t_max, color="k", ls="--", lw=0.7)
        bt.text(len(labels) - 0.6, t_max, f"$T_{{max}}$ = {t_max}", ha="right", va="bottom")
        bt.set_xticks(x, labels, rotation=35, ha="right")
        bt.set_ylim(0, t_max * 1.12)
        bt.set_ylabel("steps")
        bt.set_title(
            "(b) Restricted mean time to resolution\n(at $T_{max}$, 95 % interval)", loc="left"
        )
        for cond, label in zip(summary["condition"], labels, strict=True):
            c = survival[survival["condition"] == cond]
            if c.empty:
                continue
            km.step(c["time"], 100 * c["survival"], where="post", color=colors[cond], label=label)
            km.fill_between(
                c["time"],
                100 * c["survival_lo"],
                100 * c["survival_hi"],
                step="post",
                color=colors[cond],
                alpha=0.12,
                lw=0,
            )
        km.set_xlim(0, t_max)
        km.set_ylim(0, 102)
        km.set_xlabel("steps")
        km.set_ylabel("unresolved trials (%)")
        km.set_title(
            "(c) Kaplan–Meier: share not yet converged\n(censored at $T_{max}$; "
            "bands: 95 % log–log)",
            loc="left",
        )
        km.grid(alpha=0.3)
        km.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False, handlelength=1.2)
        save_figure(fig, path)
    return fig


def plot_beta_trend(summary: pd.DataFrame, path: Path, *, t_max: int) -> Any:
    """Write beta_trend.png/.pdf/.svg: three quantities vs β share (EIG rows); return it."""
    share = summary.get("beta_share", pd.Series(np.nan, index=summary.index)).astype(float)
    eig = summary[np.isfinite(share)].assign(beta_share=share).sort_values("beta_share")
    planner = summary.get("planner", pd.Series("", index=summary.index))
    base = summary[planner.isin(list(_BASELINE_COLORS))]
    panels = (
        (
            "mean_candidates_discovered",
            "mean_candidates_discovered_lo",
            "mean_candidates_discovered_hi",
            "candidates\ndiscovered",
        ),
        (
            "mean_vlm_queries",
            "mean_vlm_queries_lo",
            "mean_vlm_queries_hi",
            "VLM queries\nper trial",
        ),
        ("mean_time", "time_ci_low", "time_ci_high", "restricted mean\ntime (steps)"),
    )
    with style():
        fig = new_figure(SINGLE_COLUMN_IN, 4.3)
        axes = fig.subplots(3, 1, sharex=True)
        for ax, (col, lo, hi, name) in zip(axes, panels, strict=True):
            b = eig["beta_share"].to_numpy(float)
            v = eig[col].to_numpy(float)
            e = np.nan_to_num(np.vstack([v - eig[lo].to_numpy(float), eig[hi].to_numpy(float) - v]))
            ax.errorbar(
                b,
                v,
                yerr=e,
                fmt="o-",
                color="#21908d",
                capsize=2,
                elinewidth=0.8,
                label="EIG weightings",
            )
            for _, r in base.iterrows():
                c = _BASELINE_COLORS[str(r["planner"])]
                ax.axhline(float(r[col]), color=c, ls="--", lw=0.8)
                ax.axhspan(float(r[lo]), float(r[hi]), color=c, alpha=0.08, lw=0)
                ax.text(
                    1.0,
                    float(r[col]),
                    f" {r['label']}",
                    color=c,
                    va="center",
                    ha="left",
                    transform=ax.get_yaxis_transform(),
                    fontsize=7,
                )
            if len(b) >= 3 and np.ptp(v) > 0:
                from scipy.stats import spearmanr

                rho = float(spearmanr(b, v).statistic)
                ax.text(
                    0.98,
                    0.95,
                    f"Spearman ρ = {rho:+.2f}",
                    transform=ax.transAxes,
                    ha="right",
                    va="top",
                    fontsize=7,
                )
            if col == "mean_time":
                ax.set_ylim(0, t_max * 1.05)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        axes[-1].set_xticks([0, 0.25, 0.5, 0.75, 1.0])
        axes[-1].set_xlabel("semantic weight β/(α+β)")
        n = int(summary["n_trials"].max()) if len(summary) else 0
        axes[0].set_title(
            f"Trend with the semantic weight ({n} trials each;\n"
            "bars: 95 % BCa / restricted-mean intervals)",
            loc="left",
        )
        save_figure(fig, path)
    return fig
