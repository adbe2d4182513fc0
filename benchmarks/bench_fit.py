"""Wall time of the preset fit (`vlmsearch fit-preset`, issue 12's default sweep).

The fit is 18 grid cells x {Random, Coverage} x 40 paired trials (1440 trials), one
calibration (500 targets) and one Direct-Score interface study (500 targets) per cell.
Reports the wall time and the cost per trial.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fit.py [--trials 40]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    args = ap.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fit"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "vlmsearch.cli", "fit-preset", "--trials", str(args.trials),
             "--no-progress", "--out", str(out)],
            check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        wall = time.perf_counter() - t0
        timing = pd.read_csv(out / "sweep" / "timing.csv")
        n = len(timing)
        med = 1e3 * timing["wall_s"].median()
        rnd = 1e3 * timing[timing.condition == "random"]["wall_s"].median()
        print(f"fit-preset: {wall:.1f} s wall for {n} trials ({1e3 * wall / n:.0f} ms per trial "
              f"all in; trial wall time median {med:.0f} ms, Random {rnd:.0f} ms)")  # fmt: skip
        print(pd.read_csv(out / "fit.csv").head(3).to_string(index=False))


if __name__ == "__main__":
    main()
