"""Combine the scale study's `vlmsearch study search` folders into tables and one figure.

Usage (after `bash docs/scale/run.sh OUT`): ``python docs/scale/combine.py OUT`` reads
OUT/<world>/<planner>/{summary,trials,config}.csv|json (one folder per world and planner,
paired by seed: trial i uses seed i in every folder of a world) and writes, beside this file:

* ``scale_study.csv`` — one row per world and planner: the summary's rates with their Wilson
  intervals, the restricted mean time to resolution with its interval, VLM queries,
  candidates found and the median plan time;
* ``scale_study_paired.csv`` — ``eig-global`` against each other planner, paired by seed per
  world: exact McNemar on converged and on correct, Wilcoxon signed-rank on the time to
  resolution (censored at T_max), and the mean paired difference of that time with a
  percentile bootstrap interval;
* ``scale_study.png`` — time to resolution and converged share against the world's area.

It computes nothing the studies did not, except the paired statistics
(`vlmsearch.study.stats`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from vlmsearch.study.search_summary import with_intervals
from vlmsearch.study.stats import (
    bootstrap_mean_ci,
    mcnemar_exact,
    time_to_resolution,
    wilcoxon_signed_rank,
)

PLANNERS = ("random", "coverage", "frontier", "greedy", "eig", "eig-global")
OPEN = ("open20", "open40", "open60", "open100")
SPARSE = ("sparse60",)  # issue 28's own case: 60x60, N = 30
REQUERY = ("requery60",)  # open60 with search.requery_same_cell=true (table only)
MAPS = ("apartment", "office", "warehouse")
KEEP = (
    "converged_rate",
    "correct_rate",
    "mean_time",
    "mean_vlm_queries",
    "mean_candidates_discovered",
    "plan_ms_median",
)


def load(out: Path) -> tuple[pd.DataFrame, dict[str, dict[str, pd.DataFrame]]]:
    rows, trials = [], {}
    for world in (*OPEN, *SPARSE, *REQUERY, *MAPS):
        for planner in PLANNERS:
            folder = out / world / planner
            if not (folder / "summary.csv").exists():
                continue
            s = pd.read_csv(folder / "summary.csv")
            s["planner"] = planner  # the folder's name (the summary's is the registry name)
            s.insert(0, "world", world)
            preset = json.loads((folder / "config.json").read_text())["preset"]
            s["cells"] = int(preset["search"]["t_max"])  # T_max is set to the free cells
            s["n_candidates"] = int(preset["world"]["n_candidates"])
            rows.append(s)
            t = pd.read_csv(folder / "trials.csv").set_index("seed").sort_index()
            trials.setdefault(world, {})[planner] = t
    return pd.concat(rows, ignore_index=True), trials


def table(summary: pd.DataFrame) -> pd.DataFrame:
    cols = ["world", "cells", "n_candidates", "planner", "label", "n_trials"]
    return summary[cols + with_intervals(KEEP, summary)]


def paired(trials: dict[str, dict[str, pd.DataFrame]], cells: dict[str, int]) -> pd.DataFrame:
    """eig-global against every other planner, paired by seed within each world."""
    rows = []
    rng = np.random.default_rng(0)
    for world, by in trials.items():
        if "eig-global" not in by:
            continue
        a = by["eig-global"]
        for other, b in by.items():
            if other == "eig-global":
                continue
            seeds = a.index.intersection(b.index)
            da, db = a.loc[seeds], b.loc[seeds]
            t_max = cells[world]
            ta = time_to_resolution(da["steps"], da["converged"], t_max)
            tb = time_to_resolution(db["steps"], db["converged"], t_max)
            diff = np.asarray(ta, dtype=float) - np.asarray(tb, dtype=float)
            lo, hi = bootstrap_mean_ci(diff, rng)
            row = {"world": world, "a": "eig-global", "b": other, "n_pairs": len(seeds)}
            for outcome in ("converged", "correct"):
                res = mcnemar_exact(da[outcome].to_numpy(bool), db[outcome].to_numpy(bool))
                row[f"{outcome}_a"] = float(da[outcome].mean())
                row[f"{outcome}_b"] = float(db[outcome].mean())
                row[f"{outcome}_p"] = res.p
            res = wilcoxon_signed_rank(ta, tb)
            row.update(
                {
                    "time_a": float(np.mean(ta)),
                    "time_b": float(np.mean(tb)),
                    "time_diff": float(diff.mean()),
                    "time_diff_lo": lo,
                    "time_diff_hi": hi,
                    "time_a_faster": res.a_better,
                    "time_b_faster": res.b_better,
                    "time_p": res.p,
                }
            )
            rows.append(row)
    return pd.DataFrame(rows)


def markdown(tab: pd.DataFrame, worlds: tuple[str, ...]) -> str:
    present = [w for w in worlds if w in set(tab["world"])]
    head = []
    for w in present:
        sub = tab[tab["world"] == w].iloc[0]
        head.append(f"{w} ({int(sub['cells'])} cells, N = {int(sub['n_candidates'])})")
    lines = ["| planner | " + " | ".join(head) + " |", "|---|" + "---|" * len(present)]
    for what, col, fmt in (
        ("converged", "converged_rate", "{:.0%}"),
        ("correct", "correct_rate", "{:.0%}"),
        ("steps (restricted mean)", "mean_time", "{:.0f}"),
        ("VLM queries", "mean_vlm_queries", "{:.0f}"),
        ("plan ms (median)", "plan_ms_median", "{:.2f}"),
    ):
        lines.append(f"| **{what}** |" + " |" * len(present))
        for planner in PLANNERS:
            cells = []
            for w in present:
                r = tab[(tab["world"] == w) & (tab["planner"] == planner)]
                ok = len(r) and pd.notna(r[col].iloc[0])
                cells.append(fmt.format(float(r[col].iloc[0])) if ok else "—")
            lines.append(f"| {planner} | " + " | ".join(cells) + " |")
    return "\n".join(lines).replace("%", " %")


def figure(tab: pd.DataFrame, dest: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for planner in PLANNERS:
        sub = tab[(tab["planner"] == planner) & tab["world"].isin(OPEN)].sort_values("cells")
        if sub.empty:
            continue
        err = [sub["mean_time"] - sub["time_ci_low"], sub["time_ci_high"] - sub["mean_time"]]
        style = {"lw": 2.2} if planner == "eig-global" else {"lw": 1.2}
        axes[0].errorbar(
            sub["cells"], sub["mean_time"], yerr=err, marker="o", capsize=2, label=planner, **style
        )
        axes[1].plot(sub["cells"], sub["converged_rate"], marker="o", label=planner, **style)
        colour = axes[1].lines[-1].get_color()
        for worlds, marker in ((MAPS, "s"), (SPARSE, "^")):
            pts = tab[(tab["planner"] == planner) & tab["world"].isin(worlds)]
            for ax, col in ((axes[0], "mean_time"), (axes[1], "converged_rate")):
                ax.scatter(pts["cells"], pts[col], marker=marker, color=colour, facecolors="none")
    cells = sorted(set(tab["cells"]))
    axes[0].plot(cells, cells, color="#999", ls=":", lw=1, label="T_max = cells")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("cells")
    fig.suptitle(
        "circles: open grids at 2.5 %; triangles: 60x60 at 0.83 %; squares: floor plans",
        fontsize=9,
    )
    axes[0].set_yscale("log")
    axes[0].set_ylabel("steps to resolution (restricted mean)")
    axes[1].set_ylabel("converged")
    axes[1].set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(dest / "scale_study.png", dpi=110)


def main(out: Path, dest: Path) -> None:
    summary, trials = load(out)
    tab = table(summary)
    tab.to_csv(dest / "scale_study.csv", index=False, float_format="%.4g")
    cells = {w: int(tab[tab["world"] == w]["cells"].iloc[0]) for w in trials}
    pairs = paired(trials, cells)
    pairs.to_csv(dest / "scale_study_paired.csv", index=False, float_format="%.4g")
    figure(tab, dest)
    print(markdown(tab, (*OPEN, *SPARSE, *REQUERY)))
    print()
    print(markdown(tab, MAPS))
    print()
    print(pairs.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(__file__).resolve().parent)
