"""`report.md` of `vlmsearch reproduce`: our numbers beside the paper's, with the figures.

The paper (§V) reports only some numbers; cells it leaves open show "—".
The qualitative findings are checked from the data and stated as found, not
asserted: each line says whether our run shows the paper's finding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.study.conditions import PAPER_CONDITIONS, Condition
from vlmsearch.study.report_tables import (
    MIN_TRIALS_TO_JUDGE,
    READABLE,
    fmt_range,
    interface_table_lines,
    paired_table_lines,
    search_table_lines,
    small_sample_note,
)

__all__ = [
    "PAPER_INTERFACE",
    "PAPER_SEARCH",
    "calibration_summary",
    "differences",
    "findings",
    "usage_line",
    "write_report",
]

#: Interface-study numbers the paper states (GPT-4o-mini, 500 targets).
PAPER_INTERFACE: dict[str, dict[str, float]] = {
    "direct-score": {"accuracy": 0.929, "nll": 0.562, "fcr": 0.021},
    "direct-probability": {"brier": 0.120, "ece": 0.047},
}
PAPER_INTERFACE_ACCURACY_RANGE = (0.89, 0.93)
#: The interface-study condition the paper's numbers sit beside (its one benchmark; ours
#: blurs as the paper's search does). A study with a single condition shows them there.
PAPER_INTERFACE_CONDITION = "blur-uniform"

#: Search-study numbers the paper states (per condition key).
PAPER_SEARCH: dict[str, dict[str, float]] = {
    "random": {"converged_rate": 0.200},
    "coverage": {"converged_rate": 0.727},
    "eig-0.5-0.5": {"correct_rate": 0.850},
    "eig-1-0": {"mean_candidates_discovered": 8.0, "mean_vlm_queries": 16.2},
    "eig-0-1": {"mean_candidates_discovered": 6.0, "mean_vlm_queries": 12.9},
}
PAPER_EIG_CONVERGED_RANGE = (0.750, 0.925)
PAPER_EIG_ACCURACY_RANGE = (0.886, 0.971)


def _fmt(x: Any, pct: bool = False, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{100 * x:.1f} %" if pct else f"{x:.{digits}f}"


def _eig_rows(summary: pd.DataFrame, conditions: Sequence[Condition] | None = None) -> pd.DataFrame:
    """The EIG-planner rows of `summary`, ordered by β share β/(α+β) (from `get_params`)."""
    by_key = {c.key: c for c in (conditions if conditions is not None else PAPER_CONDITIONS)}
    share: dict[str, float] = {}
    for key in summary["condition"]:
        cond = by_key.get(key)
        if cond is None or cond.planner != "eig":
            continue
        p = cond.planner_params()
        share[key] = float(p["beta"]) / (float(p["alpha"]) + float(p["beta"]))
    eig = summary[summary["condition"].isin(list(share))].copy()
    eig["beta_share"] = [share[k] for k in eig["condition"]]
    return eig.sort_values("beta_share")


#: A trend over the five EIG weightings "holds" when Spearman's rho is at most this
#: (and the last is below the first); a lower last value with a weaker rho is "weak".
TREND_RHO = -0.7


def findings(
    summary: pd.DataFrame,
    conditions: Sequence[Condition] | None = None,
    *,
    paired: pd.DataFrame | None = None,
) -> list[tuple[str, str, str]]:
    """(finding, verdict, evidence) for each of the paper's qualitative claims.

    Verdicts: "holds", "weak" (right direction, not a clear trend), "does not hold", and
    "not enough trials to judge" for every claim when a condition has fewer than
    `MIN_TRIALS_TO_JUDGE` trials (the evidence is still given). With `paired`
    (`search_summary.paired_tests`) the evidence cites the paired tests too.
    """
    out = _findings(summary, conditions, paired)
    small = "n_trials" in summary.columns and len(summary) > 0
    if small and int(summary["n_trials"].min()) < MIN_TRIALS_TO_JUDGE:
        return [(c, "not enough trials to judge", e) for c, _v, e in out]
    return out


def _findings(
    summary: pd.DataFrame, conditions: Sequence[Condition] | None, paired: pd.DataFrame | None
) -> list[tuple[str, str, str]]:
    out: list[tuple[str, str, str]] = []
    by = summary.set_index("condition")
    eig = _eig_rows(summary, conditions)
    if "random" in by.index and len(eig):
        r = float(by["converged_rate"].loc["random"])
        lo = float(eig["converged_rate"].min())
        out.append(
            (
                "EIG weightings converge far more often than Random",
                "holds" if lo >= r + 0.25 else ("weak" if lo > r else "does not hold"),
                f"EIG converged "
                f"{fmt_range(lo, float(eig['converged_rate'].max()), pct=True, digits=0)}, "
                f"Random {100 * r:.0f} %" + _vs_random(paired),
            )
        )
    if len(eig) >= 3:
        for col, what in (
            ("mean_candidates_discovered", "fewer candidates discovered"),
            ("mean_vlm_queries", "fewer VLM queries"),
        ):
            vals = eig[col].to_numpy(float)
            rho, p_rho = _spearman(eig["beta_share"].to_numpy(float), vals)
            out.append(
                (
                    f"More semantic weight → {what}",
                    "holds"
                    if rho <= TREND_RHO and vals[-1] < vals[0]
                    else ("weak" if vals[-1] < vals[0] else "does not hold"),
                    f"{READABLE.get(col, col)} from β-share 0 to 1: "
                    + " → ".join(f"{v:.1f}" for v in vals)
                    + f" (Spearman ρ = {rho:+.2f}, p = {p_rho:.2f} over {len(vals)} weightings)",
                )
            )
        acc = eig["accuracy_among_converged"].to_numpy(float)
        ok = bool(np.all(np.nan_to_num(acc, nan=0.0) >= 0.8))
        out.append(
            (
                "Accuracy among converged trials stays high (≥ 80 %) for every EIG weighting",
                "holds" if ok else "does not hold",
                "accuracy among converged: " + ", ".join(_fmt(a, pct=True) for a in acc),
            )
        )
    return out


def differences(summary: pd.DataFrame) -> list[str]:
    """Explanations, read off this run's failure classes, of gaps to the paper's numbers."""
    out: list[str] = []
    by = summary.set_index("condition")
    if "random" in by.index:
        r = by.loc["random"]
        paper = PAPER_SEARCH["random"]["converged_rate"]
        if r["converged_rate"] > paper + 0.15:
            out.append(
                f"Random converges in {100 * r['converged_rate']:.0f} % of trials (paper "
                f"{100 * paper:.0f} %). Of its trials, "
                f"{100 * r['rate_timeout_target_unseen']:.0f} % timed out without ever seeing "
                f"the target and {100 * r['rate_timeout_target_seen']:.0f} % with it seen: "
                "the gap is exploration (a random walk of T_max steps with this field of "
                "view covers much of the grid), not identification. The paper does not "
                "state its field of view or sensor model; ours are in the preset line above."
            )
    if "coverage" in by.index:
        c = by.loc["coverage"]
        paper = PAPER_SEARCH["coverage"]["converged_rate"]
        if c["converged_rate"] > paper + 0.15:
            out.append(
                f"Coverage converges in {100 * c['converged_rate']:.0f} % (paper "
                f"{100 * paper:.1f} %): a lawnmower with lanes as wide as the field of view "
                "sweeps the whole grid well within T_max, so it fails only when identification "
                "does."
            )
    eig = _eig_rows(summary)
    if len(eig) and float(eig["accuracy_among_converged"].min()) > PAPER_EIG_ACCURACY_RANGE[1]:
        out.append(
            "Accuracy among converged EIG trials is above the paper's range: on these renders "
            "the VLM errs less often than GPT-4o-mini did, and with reliability weights and "
            "several looks per candidate few trials stop on a distractor."
        )
    return out


def _spearman(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(ρ, two-sided p); (0, 1) for fewer than two points or constant values."""
    from scipy.stats import spearmanr

    if len(x) < 2 or np.all(y == y[0]):
        return 0.0, 1.0
    res = spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


def _vs_random(paired: pd.DataFrame | None) -> str:
    """ "; paired McNemar vs Random: Holm p ≤ x for every weighting" (or "")."""
    if paired is None or paired.empty:
        return ""
    rows = paired[(paired["outcome"] == "converged") & (paired["condition_a"] == "random")]
    if rows.empty:
        return ""
    worst = float(rows["p_holm"].max())
    bound = "< 0.001" if worst < 0.001 else f"≤ {worst:.3f}"
    return f"; paired McNemar vs Random, Holm-adjusted p {bound} for every weighting"


def write_report(
    path: Path,
    *,
    interface_metrics: pd.DataFrame | None,
    search_summary: pd.DataFrame,
    figures: Mapping[str, str],
    settings: Mapping[str, Any],
    calibration_summary: str = "",
    search_trials: pd.DataFrame | None = None,
    paired_tests: pd.DataFrame | None = None,
    fidelity: Sequence[str] | None = None,
) -> str:
    """Render the report as Markdown, write it atomically, and return it.

    With `search_trials` (the search study's trials), the report also lists every number
    the paper states in §V-B beside ours with its 95 % interval (`study.paper_table`); with
    `paired_tests` (`search_summary.paired_tests`) the Holm-corrected paired tests; with
    `fidelity` (`study.fidelity.fidelity_lines`) the held-out seed blocks.
    """
    from vlmsearch.util import atomic_write_text

    lines = ["# vlmsearch reproduction report", ""]
    lines += [f"- **{k}**: {v}" for k, v in settings.items()]
    lines += [
        "",
        "The paper used GPT-4o-mini; these numbers come from the backend named above. "
        "The paper's number follows ours in parentheses only where the paper states it.",
        "",
    ]
    if calibration_summary:
        lines += ["## Calibration", "", calibration_summary, ""]
    if interface_metrics is not None and len(interface_metrics):
        lines += ["## VLM uncertainty-interface study (§V-A)", ""]
        pooled = interface_metrics[interface_metrics["attribute"] == "all"]
        if "condition" in pooled.columns:
            groups = list(pooled.groupby("condition", sort=False))
            for cond, part in groups:
                lines += [f"### Images: {cond}", ""]
                here = len(groups) == 1 or cond == PAPER_INTERFACE_CONDITION
                lines += interface_table_lines(part, PAPER_INTERFACE if here else None)
        else:
            lines += interface_table_lines(pooled, PAPER_INTERFACE)
        lines += [
            "Values: pooled over attributes, [95 % bootstrap interval]. The paper states its "
            "numbers for one benchmark; they sit beside the blurred condition (the paper's "
            "search setting) only.",
            "",
        ]
        lo, hi = PAPER_INTERFACE_ACCURACY_RANGE
        lines += [
            f"Paper: accuracy across interfaces {lo:.2f}–{hi:.2f}; Direct-Score best accuracy, "
            "NLL and FCR; Direct-Probability best Brier and ECE.",
            "",
        ]
        for key, alt in (("interfaces", "interface metrics"), ("reliability", "reliability")):
            if key in figures:
                lines += [f"![{alt}]({figures[key]})", ""]
    lines += ["## Search-and-identify study (§V-B)", ""]
    note = small_sample_note(search_summary)
    if note:
        lines += [note, ""]
    lines += search_table_lines(search_summary, PAPER_SEARCH)
    lo, hi = PAPER_EIG_CONVERGED_RANGE
    alo, ahi = PAPER_EIG_ACCURACY_RANGE
    lines += [
        "",
        f"Paper: EIG weightings converge in {100 * lo:.1f}–{100 * hi:.1f} % of trials, accuracy "
        f"among converged EIG trials {100 * alo:.1f}–{100 * ahi:.1f} %.",
        "",
    ]
    for key, alt in (("outcomes", "search outcomes"), ("beta_trend", "trend with β")):
        if key in figures:
            lines += [f"![{alt}]({figures[key]})", ""]
    if paired_tests is not None and len(paired_tests):
        labels = dict(zip(search_summary["condition"], search_summary["label"], strict=True))
        lines += ["## Paired tests between conditions", ""]
        lines += paired_table_lines(paired_tests, labels)
    if search_trials is not None and len(search_trials):
        from vlmsearch.study.paper_table import paper_rows, paper_table_lines

        lines += ["## Every number of §V-B: ours beside the paper's", ""]
        lines += paper_table_lines(paper_rows(search_trials))
        lines.append("")
    if fidelity:
        lines += [
            "## Held-out seed blocks",
            "",
            "The search study again on disjoint blocks of seeds (block 0: this run's own; "
            "`fidelity.csv` has every row; `study.fidelity`):",
            "",
        ]
        lines += list(fidelity)
        lines.append("")
    notes = differences(search_summary)
    if notes:
        lines += ["## Where this run differs from the paper, and why", ""]
        lines += [f"- {n}" for n in notes]
        lines.append("")
    lines += ["## The paper's qualitative findings, checked on this run", ""]
    for claim, verdict, evidence in findings(search_summary, paired=paired_tests):
        lines.append(f"- **{claim}** — {verdict}: {evidence}.")
    lines.append("")
    from vlmsearch.study.baselines import report_section  # optional: OUT/baselines, pomdp extra

    lines += report_section(Path(path).parent)
    text = "\n".join(lines)
    atomic_write_text(Path(path), text)
    return text


def calibration_summary(calibration: Any, *, n_targets: int, interface: str) -> str:
    """The report's calibration section: fitted weights per quality bin and held-out NLL.

    `calibration` is a `vlmsearch.belief.calibration.Calibration`.
    """
    weights = calibration.weights()
    return "\n".join(
        [
            f"Reliability weights w per image-quality bin (low → high quality), fitted on "
            f"{n_targets} calibration targets with {interface}:",
            "",
            *[f"- {a}: " + ", ".join(f"{w:.2f}" for w in ws) for a, ws in weights.items()],
            "",
            "Held-out NLL (nats) untempered → tempered: "
            + ", ".join(
                f"{a} {d['before']:.3f} → {d['after']:.3f}"
                for a, d in calibration.holdout_nll.items()
            ),
        ]
    )


def usage_line(summary: pd.DataFrame, capabilities: Any = None) -> str:
    """Token accounting of a search study, and its cost at list prices for a priced backend.

    `capabilities` is the backend's `vlm.base.Capabilities`: a local backend (the embedded
    VLM) estimates its tokens and costs nothing; a remote one is priced by its declared
    `pricing`, or said to be unpriced.
    """
    req = int(summary["total_vlm_requests"].sum())
    pt, ct = (
        int(summary["total_prompt_tokens"].sum()),
        int(summary["total_completion_tokens"].sum()),
    )
    line = f"VLM usage: {req} requests, {pt} prompt + {ct} completion tokens"
    if capabilities is not None and getattr(capabilities, "local", False):
        return line + " (local backend: estimated tokens, no cost)"
    price = getattr(capabilities, "pricing", None)
    line += f", ≈ ${price.cost(pt, ct):.2f}" if price else ", cost unknown (unpriced model)"
    return line
