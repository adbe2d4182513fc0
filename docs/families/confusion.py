"""How well the embedded VLM reads size and outline from pixels, and what they cost the others.

For every blur level (0, 0.25, 0.5, 0.75, 1), size (`render.SIZES`) and outline
(`render.OUTLINES`) it renders every colour x shape x pattern of the default vocabulary
`--reps` times (random pose, pattern phase and per-object style at appearance jitter 1),
degrades the view, runs the embedded perception (`percept_of`, default profile constants;
the pixel reading only, no failure model) and takes the most likely word per family.

It writes, next to this script:

* ``confusion.csv``: family (size, outline), blur, true value, answered value, rate (over
  all colours, shapes, patterns and the other new family's values);
* ``accuracy.csv``: per size, outline and blur, every family's accuracy (argmax) and the
  mean probability the perception puts on the true value (softmax of its log-likelihoods),
  so the old families' accuracy with a rim or a smaller size can be read against the
  baseline (large, rimless: the drawing before the new families existed).

Usage: python docs/families/confusion.py [--reps 2] [--seed 0]  (about a minute at reps 2)
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
from collections import Counter
from pathlib import Path

import numpy as np

from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import percept_of
from vlmsearch.world.attributes import DEFAULT_VOCABULARY
from vlmsearch.world.render import OUTLINES, SIZES, degrade, draw_style, render

BLURS = (0.0, 0.25, 0.5, 0.75, 1.0)
FAMILIES = ("color", "shape", "pattern", "size", "outline")
HERE = Path(__file__).resolve().parent


def _q_true(table: dict[str, float], truth: str) -> float:
    """softmax(table)[truth] with scalar `math` (the perception's distribution over its words)."""
    top = max(table.values())
    z = {k: math.exp(v - top) for k, v in table.items()}
    return z[truth] / sum(z.values())


def measure(reps: int, seed: int) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
    """(confusion rows, accuracy rows) of the embedded perception (module docstring)."""
    cfg = PerceptionConfig()
    rng = np.random.default_rng(seed)
    old = [DEFAULT_VOCABULARY[f].values for f in ("color", "shape", "pattern")]
    answers: dict[tuple[str, float, str], Counter[str]] = {}
    accuracy = []
    for blur, size, outline in itertools.product(BLURS, SIZES, OUTLINES):
        hits: Counter[str] = Counter()
        mass: dict[str, float] = dict.fromkeys(FAMILIES, 0.0)
        n = 0
        for colour, shape, pattern in itertools.product(*old):
            attrs = {"color": colour, "shape": shape, "pattern": pattern}
            attrs.update(size=size, outline=outline)
            for _ in range(reps):
                img = degrade(render(attrs, rng, style=draw_style(1.0, rng)), blur, rng)
                logits = percept_of(img, cfg).logits
                n += 1
                for fam in FAMILIES:
                    table = dict(logits[fam])
                    said = max(table, key=table.__getitem__)
                    hits[fam] += said == attrs[fam]
                    mass[fam] += _q_true(table, attrs[fam])
                    if fam in ("size", "outline"):
                        answers.setdefault((fam, blur, attrs[fam]), Counter())[said] += 1
        for fam in FAMILIES:
            accuracy.append(
                {
                    "size": size,
                    "outline": outline,
                    "blur": blur,
                    "family": fam,
                    "accuracy": round(hits[fam] / n, 4),
                    "mean_q_true": round(mass[fam] / n, 4),
                    "n": n,
                }
            )
    confusion = []
    for (fam, blur, truth), said in answers.items():
        words = SIZES if fam == "size" else OUTLINES
        total = sum(said.values())
        for word in words:
            confusion.append(
                {
                    "family": fam,
                    "blur": blur,
                    "true": truth,
                    "answered": word,
                    "rate": round(said[word] / total, 4),
                }
            )
    confusion.sort(key=lambda r: (FAMILIES.index(str(r["family"])), r["blur"]))
    return confusion, accuracy


def _write(path: Path, rows: list[dict[str, object]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    """Measure and write both CSV files next to this script."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2, help="renders per colour/shape/pattern")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    confusion, accuracy = measure(args.reps, args.seed)
    _write(HERE / "confusion.csv", confusion)
    _write(HERE / "accuracy.csv", accuracy)


if __name__ == "__main__":
    main()
