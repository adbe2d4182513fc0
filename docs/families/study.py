"""The families study: the paper study with 3, 4 and 5 attribute families (docs/families.md).

Reads the three `vlmsearch reproduce` runs of `docs/families/run.sh` (one folder per
vocabulary: paper, paper4, paper5) and writes, next to this file:

* ``study.csv`` — per vocabulary and condition: converged, correct (Wilson intervals), mean
  time to resolution (timeouts at T_max, bootstrap interval), candidates, VLM queries;
* ``advantage.csv`` — per vocabulary, semantic EIG's paired advantage over spatial-only EIG
  and over Coverage: the differences of converged and correct (exact McNemar p) and of the
  mean time (paired bootstrap interval), on the same seeds (the same worlds);
* ``advantage.png`` — converged and correct per condition against the number of families,
  and the paired advantage with its interval.

Run: .venv/bin/python docs/families/study.py /work/fam/out
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from vlmsearch.study.stats import (
    bootstrap_mean_ci,
    mcnemar_exact,
    time_to_resolution,
    wilson_interval,
)

HERE = Path(__file__).parent
VOCABULARIES = (("paper", 3), ("paper4", 4), ("paper5", 5))
LABELS = {
    "random": "Random",
    "coverage": "Coverage",
    "eig-1-0": "Spatial-EIG (1,0)",
    "eig-0.75-0.25": "EIG (.75,.25)",
    "eig-0.5-0.5": "Balanced (.5,.5)",
    "eig-0.25-0.75": "EIG (.25,.75)",
    "eig-0-1": "Pure-Identity (0,1)",
}
#: semantic EIG (the balanced weighting) against these, paired on seeds
BASELINES = ("eig-1-0", "coverage")
SEMANTIC = "eig-0.5-0.5"


def load(run: Path) -> tuple[pd.DataFrame, int]:
    trials = pd.read_csv(run / "search" / "trials.csv")
    config = json.loads((run / "search" / "config.json").read_text())
    return trials, int(config["preset"]["search"]["t_max"])


def rate(x: pd.Series) -> tuple[float, float, float]:
    k, n = int(x.sum()), len(x)
    lo, hi = wilson_interval(k, n)
    return k / n, lo, hi


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", type=Path, help="folder with one reproduce run per vocabulary")
    args = ap.parse_args()
    rows, adv = [], []
    rng = np.random.default_rng(0)
    for vocab, n_fam in VOCABULARIES:
        trials, t_max = load(args.runs / vocab)
        trials["time"] = time_to_resolution(trials["steps"], trials["converged"], t_max)
        for cond, label in LABELS.items():
            d = trials[trials["condition"] == cond]
            conv, correct = rate(d["converged"]), rate(d["correct"])
            lo, hi = bootstrap_mean_ci(d["time"].to_numpy(), rng)
            rows.append(
                {
                    "vocabulary": vocab,
                    "families": n_fam,
                    "condition": label,
                    "trials": len(d),
                    "converged": conv[0],
                    "converged_lo": conv[1],
                    "converged_hi": conv[2],
                    "correct": correct[0],
                    "correct_lo": correct[1],
                    "correct_hi": correct[2],
                    "mean_time": d["time"].mean(),
                    "time_lo": lo,
                    "time_hi": hi,
                    "candidates": d["candidates_discovered"].mean(),
                    "vlm_queries": d["vlm_queries"].mean(),
                }
            )
        sem = trials[trials["condition"] == SEMANTIC].set_index("seed").sort_index()
        for base in BASELINES:
            b = trials[trials["condition"] == base].set_index("seed").sort_index()
            assert (b.index == sem.index).all(), "conditions must share seeds"
            out: dict[str, object] = {
                "vocabulary": vocab,
                "families": n_fam,
                "semantic": LABELS[SEMANTIC],
                "baseline": LABELS[base],
                "pairs": len(sem),
            }
            for outcome in ("converged", "correct"):
                test = mcnemar_exact(b[outcome].to_numpy(), sem[outcome].to_numpy())
                diff = sem[outcome].astype(float).to_numpy() - b[outcome].astype(float).to_numpy()
                lo, hi = bootstrap_mean_ci(diff, rng)
                out |= {
                    f"{outcome}_diff": diff.mean(),
                    f"{outcome}_lo": lo,
                    f"{outcome}_hi": hi,
                    f"{outcome}_p": test.p,
                }
            diff = b["time"].to_numpy() - sem["time"].to_numpy()  # steps saved
            lo, hi = bootstrap_mean_ci(diff, rng)
            out |= {"steps_saved": diff.mean(), "steps_saved_lo": lo, "steps_saved_hi": hi}
            adv.append(out)
    study = pd.DataFrame(rows)
    advantage = pd.DataFrame(adv)
    study.to_csv(HERE / "study.csv", index=False, float_format="%.4f")
    advantage.to_csv(HERE / "advantage.csv", index=False, float_format="%.4f")
    plot(study, advantage)
    print(markdown(study, advantage))
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(
            study[["vocabulary", "condition", "converged", "correct", "mean_time", "vlm_queries"]]
        )
        print(advantage)


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def markdown(study: pd.DataFrame, advantage: pd.DataFrame) -> str:
    """The two tables of docs/families.md."""
    lines = [
        "| condition | 3 families: converged / correct / time / queries | 4 families "
        "| 5 families |",
        "|---|---|---|---|",
    ]
    for label in LABELS.values():
        cells = []
        for vocab, _ in VOCABULARIES:
            r = study[(study["vocabulary"] == vocab) & (study["condition"] == label)].iloc[0]
            cells.append(
                f"{pct(r['converged'])} / {pct(r['correct'])} / {r['mean_time']:.0f} / "
                f"{r['vlm_queries']:.1f}"
            )
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| families | Balanced vs | converged (pp) | correct (pp) | steps saved |",
        "|---|---|---|---|---|",
    ]
    for _, r in advantage.iterrows():
        lines.append(
            f"| {r['families']} | {r['baseline']} | {pct(r['converged_diff'])} "
            f"[{pct(r['converged_lo'])}, {pct(r['converged_hi'])}], p = {r['converged_p']:.3g} "
            f"| {pct(r['correct_diff'])} [{pct(r['correct_lo'])}, {pct(r['correct_hi'])}], "
            f"p = {r['correct_p']:.3g} | {r['steps_saved']:.0f} "
            f"[{r['steps_saved_lo']:.0f}, {r['steps_saved_hi']:.0f}] |"
        )
    return "\n".join(lines)


def plot(study: pd.DataFrame, advantage: pd.DataFrame) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for label in ("Coverage", "Spatial-EIG (1,0)", "Balanced (.5,.5)", "Pure-Identity (0,1)"):
        d = study[study["condition"] == label]
        axes[0].plot(d["families"], d["correct"], marker="o", label=label)
        axes[1].plot(d["families"], d["mean_time"], marker="o", label=label)
    axes[0].set(xlabel="attribute families", ylabel="correct", xticks=[3, 4, 5], ylim=(0, 1))
    axes[1].set(xlabel="attribute families", ylabel="mean time to resolution (steps)")
    axes[1].set_xticks([3, 4, 5])
    axes[0].legend(fontsize=8)
    for base, marker in (("Spatial-EIG (1,0)", "o"), ("Coverage", "s")):
        d = advantage[advantage["baseline"] == base]
        err = np.vstack([d["correct_diff"] - d["correct_lo"], d["correct_hi"] - d["correct_diff"]])
        axes[2].errorbar(
            d["families"], d["correct_diff"], yerr=err, marker=marker, capsize=3, label=f"vs {base}"
        )
    axes[2].axhline(0.0, color="grey", lw=0.8)
    axes[2].set(
        xlabel="attribute families",
        ylabel="Balanced − baseline, correct",
        xticks=[3, 4, 5],
        title="semantic EIG's paired advantage (95 % CI)",
    )
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "advantage.png", dpi=120)


if __name__ == "__main__":
    main()
