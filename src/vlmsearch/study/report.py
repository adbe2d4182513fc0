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
    summary: pd.DataFrame, conditions: Sequence[Condition] | None = None
) -> list[tuple[str, str, str]]:
    """(finding, verdict, evidence) for each of the paper's qualitative claims.

    Verdicts: "holds", "weak" (right direction, not a clear trend), "does not hold".
    """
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
                f"EIG converged {100 * lo:.0f}–{100 * eig['converged_rate'].max():.0f} %, "
                f"Random {100 * r:.0f} %",
            )
        )
    if len(eig) >= 3:
        for col, what in (
            ("mean_candidates_discovered", "fewer candidates discovered"),
            ("mean_vlm_queries", "fewer VLM queries"),
        ):
            vals = eig[col].to_numpy(float)
            rho = _spearman(eig["beta_share"].to_numpy(float), vals)
            out.append(
                (
                    f"More semantic weight → {what}",
                    "holds"
                    if rho <= TREND_RHO and vals[-1] < vals[0]
                    else ("weak" if vals[-1] < vals[0] else "does not hold"),
                    f"{col} from β-share 0 to 1: "
                    + " → ".join(f"{v:.1f}" for v in vals)
                    + f" (Spearman ρ = {rho:+.2f})",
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


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if len(x) < 2 or np.all(y == y[0]):
        return 0.0
    return float(spearmanr(x, y).statistic)


def write_report(
    path: Path,
    *,
    interface_metrics: pd.DataFrame | None,
    search_summary: pd.DataFrame,
    figures: Mapping[str, str],
    settings: Mapping[str, Any],
    calibration_summary: str = "",
    search_trials: pd.DataFrame | None = None,
) -> str:
    """Render the report as Markdown, write it atomically, and return it.

    With `search_trials` (the search study's trials), the report also lists every number
    the paper states in §V-B beside ours with its 95 % interval (`study.paper_table`).
    """
    from vlmsearch.study.store import atomic_write_text

    lines = ["# vlmsearch reproduction report", ""]
    lines += [f"- **{k}**: {v}" for k, v in settings.items()]
    lines += [
        "",
        "The paper used GPT-4o-mini; these numbers come from the backend named above. "
        "Where the paper gives no number the cell shows —.",
        "",
    ]
    if calibration_summary:
        lines += ["## Calibration", "", calibration_summary, ""]
    if interface_metrics is not None and len(interface_metrics):
        lines += ["## VLM uncertainty-interface study (§V-A)", ""]
        pooled = interface_metrics[interface_metrics["attribute"] == "all"]
        if "condition" in pooled.columns:
            for cond, part in pooled.groupby("condition", sort=False):
                lines += [f"### Images: {cond}", ""]
                lines += _interface_table(part)
        else:
            lines += _interface_table(pooled)
        lo, hi = PAPER_INTERFACE_ACCURACY_RANGE
        lines += [
            f"Paper: accuracy across interfaces {lo:.2f}–{hi:.2f}; Direct-Score best accuracy, "
            "NLL and FCR; Direct-Probability best Brier and ECE.",
            "",
        ]
        if "interfaces" in figures:
            lines += [f"![interface metrics]({figures['interfaces']})", ""]
    lines += ["## Search-and-identify study (§V-B)", ""]
    lines += [
        "| condition | converged | correct | accuracy among converged | mean time [95 % CI] "
        "| candidates discovered | VLM queries |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in search_summary.iterrows():
        paper = PAPER_SEARCH.get(r["condition"], {})

        def cell(col: str, value: float, pct: bool, paper: dict[str, float] = paper) -> str:
            ours = _fmt(value, pct=pct, digits=1)
            return f"{ours} (paper {_fmt(paper[col], pct=pct, digits=1)})" if col in paper else ours

        lines.append(
            f"| {r['label']} | {cell('converged_rate', r['converged_rate'], True)} "
            f"| {cell('correct_rate', r['correct_rate'], True)} "
            f"| {_fmt(r['accuracy_among_converged'], pct=True)} "
            f"| {r['mean_time']:.1f} [{r['time_ci_low']:.1f}, {r['time_ci_high']:.1f}] "
            f"| {cell('mean_candidates_discovered', r['mean_candidates_discovered'], False)} "
            f"| {cell('mean_vlm_queries', r['mean_vlm_queries'], False)} |"
        )
    lo, hi = PAPER_EIG_CONVERGED_RANGE
    alo, ahi = PAPER_EIG_ACCURACY_RANGE
    lines += [
        "",
        f"Paper: EIG weightings converge in {100 * lo:.1f}–{100 * hi:.1f} % of trials, accuracy "
        f"among converged EIG trials {100 * alo:.1f}–{100 * ahi:.1f} %.",
        "",
    ]
    if "outcomes" in figures:
        lines += [f"![search outcomes]({figures['outcomes']})", ""]
    if search_trials is not None and len(search_trials):
        from vlmsearch.study.paper_table import paper_rows, paper_table_lines

        lines += ["## Every number of §V-B: ours beside the paper's", ""]
        lines += paper_table_lines(paper_rows(search_trials))
        lines.append("")
    notes = differences(search_summary)
    if notes:
        lines += ["## Where this run differs from the paper, and why", ""]
        lines += [f"- {n}" for n in notes]
        lines.append("")
    lines += ["## The paper's qualitative findings, checked on this run", ""]
    for claim, verdict, evidence in findings(search_summary):
        lines.append(f"- **{claim}** — {verdict}: {evidence}.")
    lines.append("")
    from vlmsearch.study.baselines import report_section  # optional: OUT/baselines, pomdp extra

    lines += report_section(Path(path).parent)
    text = "\n".join(lines)
    atomic_write_text(Path(path), text)
    return text


def _interface_table(pooled: pd.DataFrame) -> list[str]:
    out = [
        "| interface | accuracy | NLL | Brier | ECE (15 bins) | FCR@0.9 (coverage) | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, r in pooled.iterrows():
        paper = PAPER_INTERFACE.get(str(r["interface"]), {})
        ptxt = ", ".join(f"{k} {v:.3f}" for k, v in paper.items()) or "—"
        out.append(
            f"| {r['interface']} | {_fmt(r['accuracy'])} | {_fmt(r['nll'])} | {_fmt(r['brier'])} "
            f"| {_fmt(r['ece'])} | {_fmt(r['fcr'])} ({_fmt(r['coverage'], pct=True)}) | {ptxt} |"
        )
    out.append("")
    return out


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
