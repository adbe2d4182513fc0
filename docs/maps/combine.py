"""Combine the map study's `vlmsearch study search` folders into one table and one figure.

Usage (after `bash docs/maps/run.sh OUT`): ``python docs/maps/combine.py OUT`` writes
``docs/maps/map_study.csv`` and ``docs/maps/map_study.png`` from OUT/<world>/summary.csv,
where <world> is each built-in map and its open grid of the same free area
(``open-<map>``). Reads only the study folders; computes nothing the studies did not.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from vlmsearch.study.search_summary import with_intervals

MAPS = ("apartment", "office", "warehouse")
COLUMNS = {
    "converged_rate": "converged",
    "correct_rate": "correct",
    "mean_time": "steps (restricted mean)",
    "mean_candidates_discovered": "candidates",
    "mean_vlm_queries": "VLM queries",
}


def main(out: Path, dest: Path) -> None:
    rows = []
    for name in MAPS:
        for world in (name, f"open-{name}"):
            s = pd.read_csv(out / world / "summary.csv")
            s.insert(0, "world", world)
            rows.append(s)
    table = pd.concat(rows, ignore_index=True)
    keep = ["world", "label", "n_trials", *with_intervals(list(COLUMNS), table)]
    table[keep].to_csv(dest / "map_study.csv", index=False, float_format="%.4g")
    paired = paired_vs_baselines(out)
    paired.to_csv(dest / "map_study_paired.csv", index=False, float_format="%.4g")
    print(markdown(table))
    print(paired.to_string(index=False))

    labels = list(dict.fromkeys(table["label"]))
    fig, axes = plt.subplots(2, len(MAPS), figsize=(4.2 * len(MAPS), 6.4), sharey="row")
    for j, name in enumerate(MAPS):
        for i, (col, title) in enumerate((("correct_rate", "correct"), ("mean_time", "steps"))):
            ax = axes[i, j]
            for k, (world, colour) in enumerate(((name, "#444"), (f"open-{name}", "#8ab"))):
                sub = table[table["world"] == world].set_index("label").reindex(labels)
                xs = [x + (k - 0.5) * 0.4 for x in range(len(labels))]
                if col == "mean_time":
                    err = [sub[col] - sub["time_ci_low"], sub["time_ci_high"] - sub[col]]
                else:
                    err = [sub[col] - sub[f"{col}_lo"], sub[f"{col}_hi"] - sub[col]]
                ax.bar(
                    xs,
                    sub[col],
                    0.4,
                    yerr=err,
                    color=colour,
                    capsize=2,
                    label="walls" if k == 0 else "open grid, same free area",
                )
            ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=7)
            if i == 0:
                ax.set_title(f"builtin:{name}")
            if j == 0:
                ax.set_ylabel(title)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(dest / "map_study.png", dpi=110)


#: Balanced EIG against the field's baselines, paired by seed within each world.
PAIRS = (("eig-0.5-0.5", "frontier"), ("eig-0.5-0.5", "greedy"), ("eig-0.5-0.5", "coverage"))


def paired_vs_baselines(out: Path) -> pd.DataFrame:
    """Exact McNemar (correct) and Wilcoxon signed-rank (time to resolution, censored at
    T_max) of Balanced against each baseline, per world, with the study's own tests."""
    import json

    from vlmsearch.study.stats import mcnemar_exact, time_to_resolution, wilcoxon_signed_rank

    rows = []
    for name in MAPS:
        for world in (name, f"open-{name}"):
            trials = pd.read_csv(out / world / "trials.csv")
            t_max = json.loads((out / world / "config.json").read_text())["preset"]["search"][
                "t_max"
            ]
            by = {k: d.set_index("seed").sort_index() for k, d in trials.groupby("condition")}
            for a, b in PAIRS:
                da, db = by[a], by[b]
                for outcome in ("correct", "time"):
                    if outcome == "correct":
                        res = mcnemar_exact(
                            da["correct"].to_numpy(bool), db["correct"].to_numpy(bool)
                        )
                    else:
                        ta = time_to_resolution(da["steps"], da["converged"], t_max)
                        tb = time_to_resolution(db["steps"], db["converged"], t_max)
                        res = wilcoxon_signed_rank(ta, tb)
                    rows.append(
                        {
                            "world": world,
                            "a": a,
                            "b": b,
                            "outcome": outcome,
                            "test": res.test,
                            "n_pairs": res.n_pairs,
                            "a_better": res.a_better,
                            "b_better": res.b_better,
                            "p_value": res.p,
                        }
                    )
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    """The docs page's table: one row per condition, walls | open grid per built-in map."""
    lines = [
        "| condition | " + " | ".join(f"{m}: walls | open" for m in MAPS) + " |",
        "|---|" + "---|---|" * len(MAPS),
    ]
    labels = list(dict.fromkeys(table["label"]))
    for what, col, fmt in (
        ("correct", "correct_rate", "{:.0%}"),
        ("steps", "mean_time", "{:.0f}"),
        ("VLM queries", "mean_vlm_queries", "{:.1f}"),
    ):
        lines.append(f"| **{what}** |" + " |" * (2 * len(MAPS)))
        for label in labels:
            cells = []
            for m in MAPS:
                for world in (m, f"open-{m}"):
                    row = table[(table["world"] == world) & (table["label"] == label)]
                    cells.append(fmt.format(float(row[col].iloc[0])) if len(row) else "—")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines).replace("%", " %")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(__file__).resolve().parent)
