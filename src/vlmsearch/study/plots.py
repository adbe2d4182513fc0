"""Figures of the interface study (the paper's Fig. 2), at IEEE double-column width.

`plot_interface_study` draws the six metrics per interface (interfaces.png) and
`plot_reliability` the reliability diagrams with per-bin answer counts
(reliability.png); both write PNG, PDF and SVG through `study.figures`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.study.figures import DOUBLE_COLUMN_IN, new_figure, save_figure, style

__all__ = [
    "INTERFACE_METRICS",
    "MIN_BIN_ANSWERS",
    "plot_interface_study",
    "plot_reliability",
    "reliability_curve",
]

#: (metrics.csv column, panel title, better direction) of the interface figure's panels.
INTERFACE_METRICS: tuple[tuple[str, str, str], ...] = (
    ("accuracy", "Accuracy", "higher is better"),
    ("nll", "NLL (nats)", "lower is better"),
    ("brier", "Brier score", "lower is better"),
    ("ece", "ECE (15 bins)", "lower is better"),
    ("fcr", "False-confidence rate @0.9", "lower is better"),
    ("coverage", "Coverage @0.9 (answers ≥ 0.9)", "context for FCR"),
)
#: Reliability bins holding fewer answers than this are drawn grey and not joined.
MIN_BIN_ANSWERS = 10

_CONDITION_COLORS = ("#1f5fa8", "#e07b20", "#3a9a48", "#8a4fb0")


def reliability_curve(
    distributions: Sequence[Sequence[float]], true_index: Sequence[int], n_bins: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean confidence, accuracy, count) per equal-width top-label confidence bin.

    Bins follow `study.metrics` ([lo, hi), the last closed); empty bins give NaN.
    """
    conf = np.array([max(d) for d in distributions], dtype=float)
    pred = np.array([int(np.argmax(d)) for d in distributions], dtype=np.int64)
    correct = (pred == np.asarray(true_index, dtype=np.int64)).astype(float)
    idx = np.minimum((conf * n_bins).astype(np.int64), n_bins - 1)
    count = np.bincount(idx, minlength=n_bins).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(idx, weights=conf, minlength=n_bins) / count
        acc = np.bincount(idx, weights=correct, minlength=n_bins) / count
    return mean_conf, acc, count


def _names(metrics: Any, interfaces: Sequence[str] | None, conditions: Sequence[str] | None):
    pooled = metrics[metrics["attribute"] == "all"]
    ifaces = (
        list(interfaces) if interfaces is not None else list(dict.fromkeys(pooled["interface"]))
    )
    conds = list(conditions) if conditions is not None else list(dict.fromkeys(pooled["condition"]))
    colors = {c: _CONDITION_COLORS[i % len(_CONDITION_COLORS)] for i, c in enumerate(conds)}
    return pooled, ifaces, conds, colors


def plot_interface_study(
    metrics: Any,
    answers: Any,
    path: Path | str,
    *,
    interfaces: Sequence[str] | None = None,
    conditions: Sequence[str] | None = None,
    title: str | None = None,
    reliability: bool = True,
) -> Path:
    """interfaces.png: six metrics per interface (pooled attributes, 95 % bootstrap CIs).

    One panel per metric of `INTERFACE_METRICS`, interfaces down the y axis, one dot with
    its interval per condition. With `reliability` also writes reliability.png beside it
    (`plot_reliability`). `metrics` and `answers` are the DataFrames of metrics.csv /
    answers.parquet. Returns the path of interfaces.png.
    """
    pooled, ifaces, conds, colors = _names(metrics, interfaces, conditions)
    y = np.arange(len(ifaces))
    off = 0.32 / max(len(conds) - 1, 1)
    with style():
        fig = new_figure(DOUBLE_COLUMN_IN, max(3.4, 1.2 + 0.64 * len(ifaces)))
        axes = fig.subplots(2, 3, sharey=True).ravel()
        for ax, (col, name, better) in zip(axes, INTERFACE_METRICS, strict=True):
            for c, cond in enumerate(conds):
                sub = pooled[pooled["condition"] == cond].set_index("interface").reindex(ifaces)
                val = sub[col].to_numpy(dtype=float)
                lo = sub.get(f"{col}_lo", sub[col]).to_numpy(dtype=float)
                hi = sub.get(f"{col}_hi", sub[col]).to_numpy(dtype=float)
                err = np.nan_to_num(
                    np.vstack([np.clip(val - lo, 0, None), np.clip(hi - val, 0, None)])
                )
                pos = y + (c - (len(conds) - 1) / 2) * off if len(conds) > 1 else y
                ax.errorbar(
                    val,
                    pos,
                    xerr=err,
                    fmt="o",
                    ms=3,
                    color=colors[cond],
                    capsize=1.5,
                    elinewidth=0.8,
                    label=cond,
                )
                missing = ~np.isfinite(val)
                for py in np.asarray(pos)[missing]:
                    ax.text(
                        0.02,
                        py,
                        "n/a",
                        transform=ax.get_yaxis_transform(),
                        va="center",
                        color=colors[cond],
                        fontsize=7,
                    )
            ax.set_title(f"{name}\n({better})")
            ax.grid(axis="x", alpha=0.3)
            ax.set_axisbelow(True)
            if col in ("accuracy", "coverage"):  # near 1: zoom in, a zero baseline hides it
                lows = pooled[pooled["interface"].isin(ifaces)].get(f"{col}_lo", pooled[col])
                floor = float(np.nanmin(lows.to_numpy(float))) if len(lows) else 0.0
                ax.set_xlim(
                    max(0.0, np.floor(20 * floor - 0.5) / 20) if np.isfinite(floor) else 0.0, 1.0
                )
            else:
                ax.set_xlim(left=0)
        axes[0].set_yticks(y, [_short(i) for i in ifaces])
        axes[0].invert_yaxis()
        if len(conds) > 1:
            fig.legend(
                *axes[0].get_legend_handles_labels(),
                title="images",
                loc="outside lower center",
                ncol=len(conds),
                frameon=False,
            )
        fig.suptitle(
            (title or "Uncertainty elicitation") + "\nall attributes pooled, 95 % bootstrap CIs"
        )
        out = Path(path)
        save_figure(fig, out)
    if reliability:
        plot_reliability(
            metrics,
            answers,
            out.with_name("reliability.png"),
            interfaces=ifaces,
            conditions=conds,
            title=title,
        )
    return out


def plot_reliability(
    metrics: Any,
    answers: Any,
    path: Path | str,
    *,
    interfaces: Sequence[str] | None = None,
    conditions: Sequence[str] | None = None,
    title: str | None = None,
    n_bins: int = 10,
) -> Any:
    """reliability.png: one reliability diagram per interface, with its answers per bin.

    Top of each panel: accuracy against mean confidence per confidence bin (10 bins,
    attributes pooled), one curve per condition; bins with fewer than `MIN_BIN_ANSWERS`
    answers are grey open circles and break the curve. Below: answers per bin (log scale),
    one bar per condition. Returns the Figure.
    """
    pooled, ifaces, conds, colors = _names(metrics, interfaces, conditions)
    ok = answers[answers["error"].fillna("") == ""]
    n_cols = 3
    n_rows = -(-len(ifaces) // n_cols)
    edges = np.linspace(0, 1, n_bins + 1)
    width = (1.0 / n_bins) / max(len(conds), 1)
    with style():
        fig = new_figure(DOUBLE_COLUMN_IN, 0.6 + 2.35 * n_rows)
        grid = fig.add_gridspec(2 * n_rows, n_cols, height_ratios=[3, 1] * n_rows)
        for k, iface in enumerate(ifaces):
            r, c = divmod(k, n_cols)
            ax = fig.add_subplot(grid[2 * r, c])
            strip = fig.add_subplot(grid[2 * r + 1, c], sharex=ax)
            ax.plot([0, 1], [0, 1], ls="--", color="0.5", lw=0.8)
            notes = []
            for j, cond in enumerate(conds):
                sub = ok[(ok["interface"] == iface) & (ok["condition"] == cond)]
                if sub.empty:
                    continue
                conf, acc, count = reliability_curve(
                    list(sub["distribution"]), list(sub["true_index"]), n_bins
                )
                solid = count >= MIN_BIN_ANSWERS
                sparse = (count > 0) & ~solid
                ax.plot(
                    np.where(solid, conf, np.nan),
                    np.where(solid, acc, np.nan),
                    "o-",
                    color=colors[cond],
                    ms=3,
                    label=cond,
                )
                ax.plot(conf[sparse], acc[sparse], "o", mfc="none", mec="0.6", ms=3)
                strip.bar(
                    edges[:-1] + (j + 0.5) * width,
                    np.where(count > 0, count, np.nan),
                    width=width,
                    color=np.where(solid, colors[cond], "0.75").tolist(),
                )
                row = pooled[(pooled["condition"] == cond) & (pooled["interface"] == iface)]
                if not row.empty:
                    notes.append(f"ECE {float(row['ece'].iloc[0]):.3f}")
            for i, note in enumerate(notes):
                ax.text(
                    0.97,
                    0.05 + 0.11 * (len(notes) - 1 - i),
                    note,
                    transform=ax.transAxes,
                    ha="right",
                    color=colors[conds[i]],
                    fontsize=7,
                )
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1.02)
            ax.set_title(_short(iface))
            ax.grid(alpha=0.3)
            ax.tick_params(labelbottom=False)
            strip.set_yscale("log")
            strip.axhline(MIN_BIN_ANSWERS, color="0.4", lw=0.6, ls=":")
            strip.set_xlabel("confidence (top label)")
            if c == 0:
                ax.set_ylabel("accuracy")
                strip.set_ylabel("answers")
        handles = [
            *(fig.axes[0].plot([], [], "o-", color=colors[c], ms=3, label=c)[0] for c in conds),
            fig.axes[0].plot(
                [],
                [],
                "o",
                mfc="none",
                mec="0.6",
                ms=3,
                label=f"bin with < {MIN_BIN_ANSWERS} answers",
            )[0],
        ]
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False)
        fig.suptitle(
            (title or "Reliability")
            + f"\nreliability per interface ({n_bins} bins, attributes pooled; "
            f"strips: answers per bin, log scale, dotted line = {MIN_BIN_ANSWERS})"
        )
        save_figure(fig, path)
    return fig


def _short(interface: str) -> str:
    return (
        interface.replace("direct-", "Direct-")
        .replace("verbal-", "Verbal-")
        .replace("token-logprob", "Token-Logprob")
        .replace("sampling", "Sampling")
        .replace("score", "Score")
        .replace("probability", "Prob.")
        .replace("top1", "Top-1")
        .replace("topk", "Top-k")
    )
