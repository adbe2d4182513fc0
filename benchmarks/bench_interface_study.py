"""Interface-study speed (issue 5 target: 500 targets x 6 interfaces on the embedded VLM <= 20 s).

Times `make_study_targets` + `run_interface_study` end to end, files and figure included, for
the default design (blurred + paired sharp condition, i.e. 2 x 500 x 6 = 6000 queries), and
reports the phases separately.

Run: .venv/bin/python benchmarks/bench_interface_study.py [--n 500] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import numpy as np

from vlmsearch.study.interface_answers import make_study_targets
from vlmsearch.study.interface_study import run_interface_study
from vlmsearch.vlm.embedded.model import EmbeddedVLM


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-sharp-twin", action="store_true")
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )
    totals = []
    for rep in range(args.repeat):
        t0 = time.perf_counter()
        sets = make_study_targets(args.n, seed=rep, sharp_twin=not args.no_sharp_twin)
        t_targets = time.perf_counter() - t0
        res = run_interface_study(EmbeddedVLM(), "all", sets, seed=rep, progress=False)
        t_run = time.perf_counter() - t0 - t_targets
        with tempfile.TemporaryDirectory() as out:
            t1 = time.perf_counter()
            res.save(out)
            t_save = time.perf_counter() - t1
        total = time.perf_counter() - t0
        totals.append(total)
        cfg = res.config
        t_query = cfg["elapsed_query_s"]
        print(
            f"run {rep}: {cfg['n_queries']} queries; targets {t_targets:.2f} s, "
            f"queries {t_query:.2f} s ({1e3 * t_query / cfg['n_queries']:.2f} ms/query), "
            f"metrics+CIs {t_run - t_query:.2f} s, files+figure {t_save:.2f} s, "
            f"total {total:.2f} s"
        )
    print(f"median total: {np.median(totals):.2f} s (target <= 20 s)")


if __name__ == "__main__":
    main()
