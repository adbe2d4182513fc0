"""The Markdown tables of report.md: readable names, 95 % intervals, the paper where it speaks.

`search_table_lines` (one row per condition, every rate with its Wilson interval, every mean
with its BCa interval, the restricted mean time with its interval), `paired_table_lines`
(the Holm-corrected paired tests of `search_summary.paired_tests`) and
`interface_table_lines` (the pooled interface metrics with their bootstrap intervals).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import pandas as pd

__all__ = [
    "MIN_TRIALS_TO_JUDGE",
    "READABLE",
    "fmt_range",
    "interface_table_lines",
    "paired_table_lines",
    "search_table_lines",
    "small_sample_note",
]

#: Findings on fewer trials per condition than this say "not enough trials to judge".
MIN_TRIALS_TO_JUDGE = 20

#: summary.csv columns as the report names them.
READABLE: dict[str, str] = {
    "converged_rate": "converged",
    "correct_rate": "correct",
    "accuracy_among_converged": "accuracy among converged",
    "mean_time": "restricted mean time to resolution (steps)",
    "median_time": "median time to resolution (steps)",
    "mean_candidates_discovered": "candidates discovered",
    "mean_vlm_queries": "VLM queries",
    "mean_failed_queries": "failed VLM queries",
}


def _nan(x: Any) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _num(x: Any, pct: bool, digits: int) -> str:
    if _nan(x):
        return "—"
    return f"{100 * float(x):.{max(digits - 2, 0)}f} %" if pct else f"{float(x):.{digits}f}"


def fmt_range(lo: float, hi: float, *, pct: bool = False, digits: int = 1) -> str:
    """ "a–b" of two values, or just "a" when they print the same (never "100–100 %")."""
    d = digits + 2 if pct else digits
    a, b = _num(lo, pct, d), _num(hi, pct, d)
    if a == b:
        return a
    return f"{a.removesuffix(' %')}–{b}" if pct else f"{a}–{b}"


def _ci(value: Any, lo: Any, hi: Any, *, pct: bool, digits: int = 1) -> str:
    """ "v [lo, hi]" with one number format; "—" where the value is undefined."""
    d = digits + 2 if pct else digits
    if _nan(value):
        return "—"
    if _nan(lo) or _nan(hi):
        return _num(value, pct, d)
    return f"{_num(value, pct, d)} [{_num(lo, pct, d).removesuffix(' %')}, {_num(hi, pct, d)}]"


def small_sample_note(summary: pd.DataFrame) -> str:
    """A caveat line when a condition has fewer than `MIN_TRIALS_TO_JUDGE` trials, else ""."""
    if "n_trials" not in summary.columns or summary.empty:
        return ""
    n = int(summary["n_trials"].min())
    if n >= MIN_TRIALS_TO_JUDGE:
        return ""
    return (
        f"**Small sample:** {n} trials per condition (fewer than {MIN_TRIALS_TO_JUDGE}). The "
        "intervals below are wide and the paper's findings are reported as *not enough trials "
        "to judge*; run at paper sizes (40 trials) before drawing conclusions."
    )


def search_table_lines(
    summary: pd.DataFrame, paper: Mapping[str, Mapping[str, float]]
) -> list[str]:
    """The search study's per-condition table: values [95 % interval] (paper value)."""
    out = [
        "| condition | trials | converged | correct | accuracy among converged "
        "| restricted mean time (steps) | median time (steps) | candidates discovered "
        "| VLM queries |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.to_dict("records"):
        stated = paper.get(str(r["condition"]), {})

        def cell(col: str, pct: bool, r: Any = r, stated: Any = stated) -> str:
            lo, hi = (
                ("time_ci_low", "time_ci_high")
                if col == "mean_time"
                else (
                    f"{col}_lo",
                    f"{col}_hi",
                )
            )
            text = _ci(r.get(col), r.get(lo), r.get(hi), pct=pct)
            if col in stated:
                text += f" (paper {_num(stated[col], pct, 3 if pct else 1)})"
            return text

        median: Any = r.get("median_time")
        cells = [
            str(r["label"]),
            str(int(r["n_trials"])),
            *(
                cell(c, True)
                for c in ("converged_rate", "correct_rate", "accuracy_among_converged")
            ),
            cell("mean_time", False),
            "not reached" if _nan(median) else f"{float(median):.0f}",
            cell("mean_candidates_discovered", False),
            cell("mean_vlm_queries", False),
        ]
        out.append("| " + " | ".join(cells) + " |")
    out += [
        "",
        "Rates: Wilson 95 % intervals. Candidates and queries: BCa bootstrap 95 % intervals. "
        "Time: non-converged trials are censored at T_max; the restricted mean is the area "
        "under the Kaplan–Meier curve up to T_max (Greenwood 95 % interval) and the median "
        'is the Kaplan–Meier median ("not reached" when fewer than half the trials converged).',
    ]
    return out


def paired_table_lines(tests: pd.DataFrame, labels: Mapping[str, str]) -> list[str]:
    """One row per compared pair: McNemar for converged/correct, Wilcoxon for time."""
    if tests.empty:
        return []
    out = [
        "| comparison (A vs B) | converged: only A / only B, p (Holm) "
        "| correct: only A / only B, p (Holm) | time: median B − A (steps), p (Holm) |",
        "|---|---|---|---|",
    ]
    keyed: dict[tuple[str, str, str], Any] = {
        (str(r["outcome"]), str(r["condition_a"]), str(r["condition_b"])): r
        for r in tests.to_dict("records")
    }
    pairs = list(dict.fromkeys(zip(tests["condition_a"], tests["condition_b"], strict=True)))

    def p(x: float, sig: bool) -> str:
        s = "< 0.001" if x < 0.001 else f"{x:.3f}"
        return f"**{s}**" if sig else s

    for a, b in pairs:
        cells = []
        for outcome in ("converged", "correct", "time"):
            r = keyed.get((outcome, a, b))
            if r is None:
                cells.append("—")
            elif outcome == "time":
                cells.append(f"{r['effect']:+.1f}, {p(r['p_holm'], bool(r['significant']))}")
            else:
                ab = f"{r['a_better']} / {r['b_better']}"
                cells.append(f"{ab}, {p(r['p_holm'], bool(r['significant']))}")
        out.append(f"| {labels.get(a, a)} vs {labels.get(b, b)} | " + " | ".join(cells) + " |")
    out += [
        "",
        "Trials are paired by seed. Converged and correct: exact McNemar test on the discordant "
        "pairs (only A succeeded / only B did). Time: Wilcoxon signed-rank test on the paired "
        "times (censored at T_max; pairs with equal times dropped). p-values are Holm-corrected "
        "within each outcome over all the comparisons listed; **bold**: below 0.05.",
        "",
    ]
    return out


def interface_table_lines(
    pooled: pd.DataFrame, paper: Mapping[str, Mapping[str, float]] | None
) -> list[str]:
    """Pooled interface metrics [95 % bootstrap CI]; the paper column only when `paper` is given."""
    head = "| interface | accuracy | NLL (nats) | Brier | ECE (15 bins) | FCR@0.9 | coverage@0.9 |"
    out = [head + (" paper (GPT-4o-mini) |" if paper is not None else ""), ""]
    out[1] = "|---" * (7 + (paper is not None)) + "|"
    for _, r in pooled.iterrows():
        cells = [
            _ci(r[m], r.get(f"{m}_lo"), r.get(f"{m}_hi"), pct=False, digits=3)
            for m in ("accuracy", "nll", "brier", "ece", "fcr")
        ]
        cells.append(_ci(r["coverage"], r.get("coverage_lo"), r.get("coverage_hi"), pct=True))
        line = f"| {r['interface']} | " + " | ".join(cells) + " |"
        if paper is not None:
            stated = paper.get(str(r["interface"]), {})
            names = {"accuracy": "accuracy", "nll": "NLL", "brier": "Brier", "ece": "ECE"}
            text = ", ".join(f"{names.get(k, k.upper())} {v:.3f}" for k, v in stated.items())
            line += f" {text or '—'} |"
        out.append(line)
    out.append("")
    return out
