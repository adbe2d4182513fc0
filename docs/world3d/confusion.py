"""How well the embedded VLM's 3D reader reads colour and kind from first-person crops.

It renders `--n` held-out crops (`world3d.targets.render_crops` from
``np.random.default_rng(--seed)``: not the reader's reference split,
`perception3d.REFERENCE_SEED`, and not a study's target set, which spawns from its own
root ``SeedSequence``), reads each
with `perception3d.read_crop` (the pixel reading only, no failure model) and takes the most
likely word per family. Distances are binned in bands of the camera-to-object distance.

It writes, next to this script:

* ``confusion.csv``: family (color, kind), band, true value, answered value, rate, n (the
  crops of that true value in the band);
* ``accuracy.csv``: per family and band (and "all"), the number of crops, the accuracy
  (argmax), the mean probability on the true value, the NLL (nats) and the ECE (10
  equal-width confidence bins) of the reader's softmax, the mean crop quality.

Usage: python docs/world3d/confusion.py [--n 1050] [--seed 1]  (about a minute)
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from vlmsearch.vlm.embedded import perception3d as p3
from vlmsearch.world3d.targets import render_crops

HERE = Path(__file__).resolve().parent
BANDS = ((0.0, 2.0), (2.0, 4.0), (4.0, 6.0))


def band_of(d: float) -> str:
    for lo, hi in BANDS:
        if lo <= d < hi or (hi == BANDS[-1][1] and d == hi):
            return f"{lo:g}-{hi:g} m"
    raise ValueError(d)


def ece(conf: np.ndarray, correct: np.ndarray, bins: int = 10) -> float:
    idx = np.minimum((conf * bins).astype(int), bins - 1)
    total = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            total += m.mean() * abs(conf[m].mean() - correct[m].mean())
    return float(total)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1050)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    crops = render_crops(args.n, p3.KINDS_3D, p3.COLOURS_3D, rng=np.random.default_rng(args.seed))
    rows = []
    for c in crops:
        r = p3.read_crop(c.image)
        for fam, values, truth in (
            ("color", p3.COLOURS_3D, c.colour),
            ("kind", p3.KINDS_3D, c.kind),
        ):
            if r.found:
                z = np.array([r.logits[fam][v] for v in values])
                q = np.exp(z - z.max())
                q /= q.sum()
            else:
                q = np.full(len(values), 1.0 / len(values))
            k = int(np.argmax(q))
            p_true = float(q[values.index(truth)])
            rows.append(
                (fam, band_of(c.distance_m), truth, values[k], p_true, float(q[k]), r.quality)
            )
    with (HERE / "confusion.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["family", "band", "true", "answered", "rate", "n"])
        for fam, values in (("color", p3.COLOURS_3D), ("kind", p3.KINDS_3D)):
            for band in [band_of(lo) for lo, _ in BANDS]:
                for t in values:
                    sel = [r for r in rows if r[0] == fam and r[1] == band and r[2] == t]
                    for a in values:
                        rate = sum(r[3] == a for r in sel) / len(sel) if sel else float("nan")
                        w.writerow([fam, band, t, a, f"{rate:.4f}", len(sel)])
    with (HERE / "accuracy.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["family", "band", "n", "accuracy", "p_true", "nll", "ece", "quality"])
        for fam in ("color", "kind"):
            for band in [*(band_of(lo) for lo, _ in BANDS), "all"]:
                sel = [r for r in rows if r[0] == fam and (band == "all" or r[1] == band)]
                correct = np.array([r[2] == r[3] for r in sel], dtype=float)
                p_true = np.array([r[4] for r in sel])
                conf = np.array([r[5] for r in sel])
                nll = -np.log(np.maximum(p_true, 1e-12)).mean()
                quality = np.mean([r[6] for r in sel])
                stats = (correct.mean(), p_true.mean(), nll, ece(conf, correct), quality)
                w.writerow([fam, band, len(sel), *(f"{x:.3f}" for x in stats)])
    print((HERE / "accuracy.csv").read_text())


if __name__ == "__main__":
    main()
