"""Fidelity on held-out seed blocks: the paper's §V-B numbers per block of seeds and pooled.

`vlmsearch reproduce --blocks K` runs the paper's search study (7 conditions × T paired
trials) once on the run's own seeds ``seed .. seed + T − 1`` — block 0, the seeds the
`paper` preset was fitted on when ``seed`` = 0 (docs/fit.md) — and again on K disjoint
held-out blocks: block b uses seeds ``seed + b·T .. seed + (b + 1)·T − 1``, every other
setting (preset, calibration, interface, backend) the same. Each block gets the §V-B table
of `study.paper_table` (ours with 95 % intervals, inside under the lenient rule and under
the strict one), and the held-out blocks together get it once more, *pooled* (K·T trials
per condition: narrower intervals, so the strict test is sharper there).

Why blocks and not one bigger run: a number that is inside on the fit's own seeds and
outside on fresh ones was fitted to noise; one held-out run of T trials can be lucky; K
blocks show how often a number lands inside (`inside` per block) and where the pooled
estimate sits.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from vlmsearch.errors import ConfigError
from vlmsearch.study.paper_table import paper_rows

__all__ = [
    "MAX_BLOCKS",
    "POOLED",
    "block_seed",
    "check_blocks",
    "fidelity_frame",
    "fidelity_lines",
]

#: Most held-out blocks one run takes (`--blocks`).
MAX_BLOCKS = 20

#: The `block` label of the held-out blocks pooled.
POOLED = "held-out pooled"

COLUMNS = (
    "block",
    "seeds",
    "number",
    "paper_low",
    "paper_high",
    "ours",
    "ci_low",
    "ci_high",
    "n",
    "inside",
    "inside_strict",
    "gap",
    "pct",
    "role",
)


def check_blocks(blocks: object) -> int:
    """The number of held-out blocks as an int in [0, `MAX_BLOCKS`], else `ConfigError`."""
    if isinstance(blocks, bool) or not isinstance(blocks, int) or not 0 <= blocks <= MAX_BLOCKS:
        raise ConfigError(f"--blocks must be an integer in [0, {MAX_BLOCKS}], got {blocks!r}")
    return int(blocks)


def block_seed(seed: int, block: int, trials: int) -> int:
    """First seed of block `block` (0: the run's own seeds) of `trials` seeds each."""
    return int(seed) + int(block) * int(trials)


def _seed_span(trials: pd.DataFrame) -> str:
    s = trials["seed"].astype(int)
    return f"{int(s.min())}–{int(s.max())}" if len(s) else "—"


def fidelity_frame(blocks: Mapping[int, pd.DataFrame], *, seed: int = 0) -> pd.DataFrame:
    """One row per (block, §V-B number): `COLUMNS`. `blocks` maps block index -> trials.csv
    of that block's search study; blocks >= 1 are held out and are also pooled (`POOLED`).
    `seed` seeds the bootstrap intervals (the same for every block)."""
    rows = []
    held = [blocks[b] for b in sorted(blocks) if b >= 1]
    groups: list[tuple[str, pd.DataFrame]] = [(str(b), blocks[b]) for b in sorted(blocks)]
    if held:
        groups.append((POOLED, pd.concat(held, ignore_index=True)))
    for label, trials in groups:
        span = _seed_span(trials)
        for r in paper_rows(trials, seed=seed):
            rows.append(
                {
                    "block": label,
                    "seeds": span,
                    "number": r.name,
                    "paper_low": r.paper_low,
                    "paper_high": r.paper_high,
                    "ours": r.ours,
                    "ci_low": r.ci_low,
                    "ci_high": r.ci_high,
                    "n": r.n,
                    "inside": r.inside,
                    "inside_strict": r.inside_strict,
                    "gap": r.gap,
                    "pct": r.pct,
                    "role": r.role,
                }
            )
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _fmt(x: float, pct: bool) -> str:
    return f"{100 * x:.1f} %" if pct else f"{x:.2f}"


def fidelity_lines(frame: pd.DataFrame) -> list[str]:
    """Markdown: per block, how many numbers are inside (lenient, strict) and which are not;
    then, per number, ours with its interval in every block and pooled."""
    out = [
        "| block | seeds | inside (lenient) | strictly inside | outside (lenient) | not strictly |",
        "|---|---|---|---|---|---|",
    ]
    for label, d in frame.groupby("block", sort=False):
        n = len(d)
        lenient = d["inside"].fillna(False).astype(bool)
        strict = d["inside_strict"].fillna(False).astype(bool)
        off = ", ".join(d.loc[~lenient, "number"]) or "—"
        loose = ", ".join(d.loc[lenient & ~strict, "number"]) or "—"
        name = "0 (the run's own seeds)" if str(label) == "0" else str(label)
        out.append(
            f"| {name} | {d['seeds'].iloc[0]} | {int(lenient.sum())} of {n} | "
            f"{int(strict.sum())} of {n} | {off} | {loose} |"
        )
    labels = list(dict.fromkeys(frame["block"]))
    out += ["", "| number | paper | " + " | ".join(labels) + " |"]
    out.append("|---|---|" + "---|" * len(labels))
    for number, d in frame.groupby("number", sort=False):
        pct = bool(d["pct"].iloc[0])
        lo, hi = float(d["paper_low"].iloc[0]), float(d["paper_high"].iloc[0])
        paper = _fmt(lo, pct) if lo == hi else f"{_fmt(lo, pct)}–{_fmt(hi, pct)}"
        cells = []
        for label in labels:
            r = d[d["block"] == label]
            if not len(r):
                cells.append("—")
                continue
            r0 = r.iloc[0]
            mark = "" if r0["inside_strict"] else ("*" if r0["inside"] else "**")
            cells.append(
                f"{mark}{_fmt(r0['ours'], pct)} [{_fmt(r0['ci_low'], pct)}, "
                f"{_fmt(r0['ci_high'], pct)}]{mark}"
            )
        out.append(f"| {number} | {paper} | " + " | ".join(cells) + " |")
    out += [
        "",
        "Unmarked: strictly inside; *italic*: inside only under the lenient rule (the "
        "interval overlaps the paper's range, the point estimate is more than the "
        "interval's half-width away); **bold**: outside.",
    ]
    return out
