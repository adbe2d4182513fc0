"""Paired comparison of query policies against `every` on the same seeds (docs/querying.md).

Each argument is a search study folder (its `trials.csv`), the first one `every`; each
other policy is compared with it on the seeds both ran: VLM queries (mean, the relative
change with a paired bootstrap interval), converged and correct (rates, the paired
difference in percentage points with a BCa bootstrap interval, exact McNemar p), steps.
Prints a Markdown table and writes it as CSV to --out.

Usage: python docs/querying/decisive_paired.py EVERY_DIR POLICY_DIR [...] --out paired.csv
       [--figure paired.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from vlmsearch.study.stats import bca_mean_interval, bootstrap_interval, mcnemar_exact


def _policy(folder: Path) -> str:
    if not (folder / "config.json").exists():  # a `study query` arm: named by its folder
        return folder.name.replace("-", ":", 1) if folder.name != "every" else "every"
    cfg = json.loads((folder / "config.json").read_text())
    preset = cfg.get("preset", {})
    return str(preset.get("search", {}).get("query_policy") or "every")


def compare(base: Path, other: Path, rng: np.random.Generator) -> dict[str, object]:
    a = pd.read_csv(base / "trials.csv")
    b = pd.read_csv(other / "trials.csv")
    m = a.merge(b, on=["condition", "seed"], suffixes=("_a", "_b"))
    qa, qb = m["vlm_queries_a"].to_numpy(float), m["vlm_queries_b"].to_numpy(float)
    pair = np.stack([qa, qb], axis=1)

    def ratio(res: np.ndarray) -> np.ndarray:  # (n_boot, n, 2) -> relative change of means
        return res[..., 1].mean(axis=1) / res[..., 0].mean(axis=1) - 1.0

    q_lo, q_hi = bootstrap_interval(pair, rng, ratio, n_boot=4000)
    row: dict[str, object] = {
        "policy": _policy(other),
        "pairs": len(m),
        "queries_every": qa.mean(),
        "queries": qb.mean(),
        "queries_change": qb.mean() / qa.mean() - 1.0,
        "queries_change_lo": q_lo,
        "queries_change_hi": q_hi,
        "steps_every": m["steps_a"].mean(),
        "steps": m["steps_b"].mean(),
    }
    for col in ("converged", "correct"):
        x, y = m[f"{col}_a"].astype(bool).to_numpy(), m[f"{col}_b"].astype(bool).to_numpy()
        d = y.astype(float) - x.astype(float)
        lo, hi = bca_mean_interval(d, rng, n_resamples=4000)
        row |= {
            f"{col}_every": x.mean(),
            col: y.mean(),
            f"{col}_pp": 100 * d.mean(),
            f"{col}_pp_lo": 100 * lo,
            f"{col}_pp_hi": 100 * hi,
            f"{col}_mcnemar_p": mcnemar_exact(x, y).p,
        }
    return row


def figure(rows: list[dict[str, object]], path: Path) -> None:
    """Queries per trial against converged and correct, `every` and each policy (95 %)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlmsearch.study.stats import wilson_interval

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharex=True)
    first = rows[0]
    n = int(first["pairs"])  # type: ignore[call-overload]
    points = [("every", first["queries_every"], first["converged_every"], first["correct_every"])]
    points += [(r["policy"], r["queries"], r["converged"], r["correct"]) for r in rows]
    for ax, col, k in ((axes[0], "converged", 2), (axes[1], "correct", 3)):
        for label, q, *rates in points:
            rate = float(rates[k - 2])  # type: ignore[arg-type]
            lo, hi = wilson_interval(round(rate * n), n)
            ax.errorbar(float(q), 100 * rate, yerr=[[100 * (rate - lo)], [100 * (hi - rate)]],  # type: ignore[arg-type]
                        fmt="o", capsize=3, label=str(label))  # fmt: skip
        ax.set_xlabel("VLM queries per trial")
        ax.set_ylabel(f"{col} % (95 % Wilson)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Balanced EIG, {n} paired trials per policy", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("every", type=Path)
    ap.add_argument("others", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("paired.csv"))
    ap.add_argument("--figure", type=Path, default=None)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = [compare(args.every, o, rng) for o in args.others]
    pd.DataFrame(rows).to_csv(args.out, index=False)
    if args.figure is not None:
        figure(rows, args.figure)
    print("| policy | pairs | VLM queries | Δ queries [95 %] | converged | Δ pp [95 %], McNemar p "
          "| correct | Δ pp [95 %], McNemar p | steps |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| `{r['policy']}` | {r['pairs']} | {r['queries']:.1f} (every {r['queries_every']:.1f}) "
            f"| {100 * r['queries_change']:+.0f} % [{100 * r['queries_change_lo']:+.0f}, "  # type: ignore[operator]
            f"{100 * r['queries_change_hi']:+.0f}] | {100 * r['converged']:.1f} % "  # type: ignore[operator]
            f"| {r['converged_pp']:+.1f} [{r['converged_pp_lo']:+.1f}, {r['converged_pp_hi']:+.1f}], "
            f"p = {r['converged_mcnemar_p']:.2g} | {100 * r['correct']:.1f} % "  # type: ignore[operator]
            f"| {r['correct_pp']:+.1f} [{r['correct_pp_lo']:+.1f}, {r['correct_pp_hi']:+.1f}], "
            f"p = {r['correct_mcnemar_p']:.2g} | {r['steps']:.0f} (every {r['steps_every']:.0f}) |"
        )


if __name__ == "__main__":
    main()
