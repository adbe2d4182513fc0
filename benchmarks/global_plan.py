"""Planning time of ``eig-global`` against ``eig`` at 100×100, per step of real episodes.

Issue 28 target: the median plan time of the new planner at most 5 ms at 100×100 on one
core. Each row runs whole episodes (paper preset, N = 250 — the paper's 2.5 % density —,
T_max = --steps) with one planner and reports the median and p90 of the per-step planning
time the agent measured (`EpisodeResult.plan_ms_median`, pooled over the episodes' steps
through their traces), on the open 100×100 grid and on the 100×100 rooms map of
`map_plan.py` (walls, doors, furniture). The eig rows are the baseline on the same seeds.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/global_plan.py [--seeds 3] [--steps 300]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy is imported

import argparse
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from map_plan import SIDE, rooms_map, write_text_map
from vlmsearch.config import VLMConfig, get_preset
from vlmsearch.episode import default_backend, run_episode


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    map_file = Path(tempfile.mkdtemp()) / "rooms100.txt"
    write_text_map(rooms_map(), map_file)
    paper = get_preset("paper")
    vlm = default_backend(VLMConfig())
    print(
        "\n| 100x100, N=250, paper preset | planner | steps | median ms | p90 ms |"
        "\n|---|---|---|---|---|"
    )
    for label, world in (
        ("open grid", {"width": SIDE, "height": SIDE, "n_candidates": 250}),
        ("rooms map", {"map": str(map_file), "n_candidates": 250}),
    ):
        preset = paper.with_overrides(world=world, search={"t_max": args.steps})
        for planner in ("eig", "eig-global"):
            ms: list[float] = []
            for s in range(1, args.seeds + 1):
                res = run_episode(preset, planner, {}, s, backend=vlm, record_trace=True)
                ms += [float(r.plan_ms) for r in res.trace or () if r.plan_ms is not None]
            arr = np.asarray(ms)
            print(
                f"| {label} | {planner} | {arr.size} | {np.median(arr):.2f} |"
                f" {np.percentile(arr, 90):.2f} |"
            )


if __name__ == "__main__":
    main()
