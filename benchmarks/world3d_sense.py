"""One sensing step of the 3D world (issue 29 target: <= 50 ms median): a 4-view panorama
at 160x120 (RGB + depth), the detector on it, and a 64 px crop of every detection.

20x20 open grid (1 m cells), 10 candidates on random cells, the robot on a new random free
cell each step; pinned to one CPU core (os.sched_setaffinity) before the engine starts, so
Mesa's llvmpipe rasteriser also runs on that core. Scene build (texture decoding) is timed
apart.

Run: .venv/bin/python benchmarks/world3d_sense.py [--steps 200] [--cores 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--candidates", type=int, default=10)
    ap.add_argument("--cores", type=int, default=1)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.cores]))

    from vlmsearch.world.floorplan import FloorPlan
    from vlmsearch.world3d.camera import CameraConfig, render_panorama
    from vlmsearch.world3d.crops import detection_crop
    from vlmsearch.world3d.detector import DetectorConfig, detect
    from vlmsearch.world3d.scene import COLOURS, KINDS, Candidate3D, build_scene

    rng = np.random.default_rng(0)
    plan = FloorPlan.open(20, 20)
    cells = plan.free_cells()
    picks = rng.choice(len(cells), size=args.candidates + args.steps, replace=True)
    kinds, colours = list(KINDS), list(COLOURS)
    chosen = rng.choice(len(cells), size=args.candidates, replace=False)
    cands = [
        Candidate3D(tuple(cells[c]), kinds[i % len(kinds)], colours[i % len(colours)])
        for i, c in enumerate(chosen)
    ]
    taken = {tuple(cells[c]) for c in chosen}
    t0 = time.perf_counter()
    scene = build_scene(plan, cands, rng=rng)
    build_s = time.perf_counter() - t0
    camera, detector = CameraConfig(views=4, width=160, height=120), DetectorConfig()
    robot = [tuple(cells[p]) for p in picks if tuple(cells[p]) not in taken]

    render_ms, detect_ms, crop_ms, total_ms, n_det = [], [], [], [], []
    for step in range(args.steps + 5):
        cell = robot[step % len(robot)]
        heading = float(rng.uniform(-np.pi, np.pi))
        t0 = time.perf_counter()
        pano = render_panorama(scene, cell, camera, heading)
        t1 = time.perf_counter()
        found = detect(pano, scene.volumes, detector, rng=rng)
        t2 = time.perf_counter()
        for d in found:
            detection_crop(pano, d.view, d.box, size=64)
        t3 = time.perf_counter()
        if step >= 5:  # warm-up: first renders compile the display list
            render_ms.append((t1 - t0) * 1e3)
            detect_ms.append((t2 - t1) * 1e3)
            crop_ms.append((t3 - t2) * 1e3)
            total_ms.append((t3 - t0) * 1e3)
            n_det.append(len(found))
    scene.close()

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"machine: {platform.machine()}, python {platform.python_version()}, cores used: "
          f"{cores}, LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')}")  # fmt: skip
    print(f"scene build (first in process, textures decoded): {build_s:.2f} s")
    print(f"{args.steps} steps, {args.candidates} candidates, 4 views 160x120, "
          f"mean {np.mean(n_det):.1f} detections/step")  # fmt: skip
    for name, t in (("render (4 views)", render_ms), ("detect", detect_ms),
                    ("crops", crop_ms), ("step total", total_ms)):  # fmt: skip
        print(f"{name:17s} median {np.median(t):6.2f} ms  p90 {np.percentile(t, 90):6.2f} ms")
    print(f"target <= 50 ms per step: {'met' if np.median(total_ms) <= 50 else 'NOT met'}")


if __name__ == "__main__":
    main()
