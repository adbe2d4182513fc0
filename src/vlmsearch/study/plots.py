"""Figures of the studies (the only module that plots).

`plot_interface_study` draws the paper's Fig. 2 from the interface study's tables. Figures are
built on a bare `matplotlib.figure.Figure` (no pyplot state) and written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.study.store import atomic_write

__all__ = ["INTERFACE_METRICS", "plot_interface_study", "reliability_curve"]

#: (metrics.csv column, panel title, better direction) of the interface figure's top row.
INTERFACE_METRICS: tuple[tuple[str, str, str], ...] = (
    ("accuracy", "Accuracy", "higher is better"),
    ("nll", "NLL (nats)", "lower is better"),
    ("brier", "Brier score", "lower is better"),
    ("ece", "ECE (15 bins)", "lower is better"),
    ("fcr", "False-confidence rate @0.9", "lower is better"),
)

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


def plot_interface_study(
    metrics: Any,
    answers: Any,
    path: Path | str,
    *,
    interfaces: Sequence[str] | None = None,
    conditions: Sequence[str] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Fig. 2: five metrics per interface (pooled attributes, 95 % CI bars) + reliability diagrams.

    `metrics` and `answers` are the DataFrames of `metrics.csv` / `answers.parquet`. Top row:
    accuracy, NLL, Brier, ECE, FCR@0.9 per interface, one bar per condition. Bottom row: one
    reliability diagram per interface (10 confidence bins, all attributes pooled, one curve
    per condition, grey bars = share of answers per bin). Returns the written path.
    """
    from matplotlib.figure import Figure

    pooled = metrics[metrics["attribute"] == "all"]
    ifaces = (
        list(interfaces) if interfaces is not None else list(dict.fromkeys(pooled["interface"]))
    )
    conds = list(conditions) if conditions is not None else list(dict.fromkeys(pooled["condition"]))
    n_if = len(ifaces)
    fig = Figure(figsize=(max(17.0, 2.9 * n_if), 9.5), dpi=dpi, layout="constrained")
    top, bottom = np.asarray(fig.subfigures(2, 1, height_ratios=(1.1, 1.0)), dtype=object)
    x = np.arange(n_if)
    width = 0.8 / max(len(conds), 1)
    labels = [_short(i) for i in ifaces]
    colors = {c: _CONDITION_COLORS[i % len(_CONDITION_COLORS)] for i, c in enumerate(conds)}
    axes = top.subplots(1, len(INTERFACE_METRICS))
    for ax, (col, name, better) in zip(axes, INTERFACE_METRICS, strict=True):
        for c, cond in enumerate(conds):
            sub = pooled[pooled["condition"] == cond].set_index("interface").reindex(ifaces)
            val = sub[col].to_numpy(dtype=float)
            lo = sub.get(f"{col}_lo", sub[col]).to_numpy(dtype=float)
            hi = sub.get(f"{col}_hi", sub[col]).to_numpy(dtype=float)
            err = np.nan_to_num(np.vstack([np.clip(val - lo, 0, None), np.clip(hi - val, 0, None)]))
            pos = x + (c - (len(conds) - 1) / 2) * width
            ax.bar(
                pos,
                np.nan_to_num(val),
                width,
                yerr=err,
                capsize=3,
                color=colors[cond],
                label=cond,
                error_kw={"elinewidth": 1.0},
            )
            if col == "fcr":  # FCR is read with its coverage; undefined when coverage is 0
                cov = sub["coverage"].to_numpy(dtype=float)
                for px, v, cv, h in zip(pos, val, cov, np.nan_to_num(hi), strict=True):
                    label = "n/a" if not np.isfinite(v) else f"{v:.3f}"
                    ax.text(
                        px,
                        max(h, 0.0),
                        f" {label} (cov {cv:.2f})",
                        ha="center",
                        va="bottom",
                        fontsize=8.5,
                        rotation=90,
                    )
        ax.set_title(f"{name}\n({better})", fontsize=12)
        ax.set_xticks(x, labels, rotation=40, ha="right", fontsize=10)
        ax.tick_params(axis="y", labelsize=10)
        if col == "accuracy":
            ax.set_ylim(0, 1.05)
        ax.set_ylim(bottom=0)
        if col == "fcr":
            ax.set_ylim(top=max(0.1, 1.6 * ax.get_ylim()[1]))
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    axes[0].set_ylabel("all attributes pooled", fontsize=11)
    if len(conds) > 1:
        top.legend(
            *axes[0].get_legend_handles_labels(),
            title="condition",
            loc="outside right upper",
            fontsize=10,
            title_fontsize=10,
        )
    top.suptitle(
        "Discrimination and calibration per interface (bars: 95 % bootstrap CI)", fontsize=13
    )

    ok = answers[answers["error"].fillna("") == ""]
    raxes = bottom.subplots(1, n_if, sharey=True, squeeze=False)[0]
    for ax, iface in zip(raxes, ifaces, strict=True):
        ax.plot([0, 1], [0, 1], ls="--", color="0.5", lw=1, label="perfect calibration")
        notes: list[tuple[str, float]] = []
        for cond in conds:
            sub = ok[(ok["interface"] == iface) & (ok["condition"] == cond)]
            if sub.empty:
                continue
            conf, acc, count = reliability_curve(list(sub["distribution"]), list(sub["true_index"]))
            keep = count > 0
            ax.plot(conf[keep], acc[keep], lw=1.5, color=colors[cond], label=cond)
            ax.scatter(
                conf[keep],
                acc[keep],
                s=8 + 120 * np.sqrt(count[keep] / count.sum()),
                color=colors[cond],
                zorder=3,
            )
            row = pooled[(pooled["condition"] == cond) & (pooled["interface"] == iface)]
            if not row.empty:
                notes.append((cond, float(row["ece"].iloc[0])))
        for i, (cond, e) in enumerate(reversed(notes)):
            ax.text(
                0.97,
                0.03 + 0.07 * i,
                f"ECE {e:.3f}",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=9.5,
                color=colors[cond],
            )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_title(_short(iface), fontsize=12)
        ax.set_xlabel("confidence (top-label)", fontsize=10)
        ax.tick_params(labelsize=9)
        ax.grid(alpha=0.3)
    raxes[0].set_ylabel("accuracy", fontsize=11)
    raxes[0].legend(fontsize=8, loc="upper left")
    bottom.suptitle(
        "Reliability diagrams (10 confidence bins, attributes pooled; marker area ~ share of "
        "answers, ECE in the condition's colour)",
        fontsize=12,
    )
    fig.suptitle(title or "Uncertainty elicitation: discrimination and calibration", fontsize=15)
    out = Path(path)
    atomic_write(out, lambda p: fig.savefig(p, format="png"))
    return out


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
