"""Seeds decide, the CPU does not: the same trials and answers under every BLAS kernel and
SIMD level.

`probe.py` runs a small study (the seven paper conditions plus frontier and greedy, the
fitted `paper` preset and the first version's `wide-view`, 2 paired trials each) and every
interface's embedded-VLM answer to 24 blurred targets, in a subprocess per setting: the
default and two other OpenBLAS kernels (``OPENBLAS_CORETYPE``; those this CPU can run), one
BLAS thread, and numpy with its best SIMD level disabled (``NPY_DISABLE_CPU_FEATURES``).
Every `trials.csv` and the answer text must be byte-identical to the default run's. The
probe also reports which kernel and SIMD level really ran, so a setting the machine ignored
cannot pass silently.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

PROBE = Path(__file__).with_name("probe.py")
SRC = Path(__file__).resolve().parents[2] / "src"
FILES = ("trials-paper.csv", "trials-wide-view.csv", "answers.txt")


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def _kernels(default: str | None) -> list[str]:
    """Two OpenBLAS x86-64 kernels this CPU can execute, other than the default one."""
    flags = _cpu_flags()
    out = ["Prescott", "Nehalem"]
    if "avx" in flags:
        out.insert(1, "Sandybridge")
    if {"avx2", "fma"} <= flags:
        out.append("Haswell")
    # OpenBLAS reports Prescott's kernels as "Katmai"
    return [k for k in out if k.lower() != (default or "").lower()][:2]


def _run(tmp: Path, name: str, env: dict[str, str]) -> dict[str, object]:
    out = tmp / name
    full = {**os.environ, **env, "PYTHONPATH": str(SRC)}
    proc = subprocess.run(
        [sys.executable, str(PROBE), str(out)],
        env=full,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    info["out"] = str(out)
    return info


def _simd_disable(runtime: dict[str, object]) -> str | None:
    """The NPY_DISABLE_CPU_FEATURES value that turns off numpy's best dispatched level."""
    found = set(runtime["simd"])  # type: ignore[arg-type]
    for group in ("X86_V4", "X86_V3"):  # numpy >= 2.4 names levels
        if group in found:
            return group
    for feats in ("AVX512F AVX512CD AVX512_SKX", "AVX2 FMA3"):  # numpy < 2.4
        if all(f in found for f in feats.split()):
            return feats
    return None


@pytest.mark.timeout(1200)
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 kernels")
def test_trials_and_answers_are_the_same_under_every_kernel_and_simd_level(
    tmp_path: Path,
) -> None:
    base = _run(tmp_path, "default", {})
    blas = base["runtime"]["blas"]  # type: ignore[index]
    default_kernel = blas[0][1] if blas else None  # type: ignore[index]
    disable = _simd_disable(base["runtime"])  # type: ignore[arg-type]
    if disable is None:  # a CPU at numpy's baseline: only the BLAS kernels can differ
        warnings.warn("no numpy SIMD level above the baseline to disable", stacklevel=1)
    settings = {
        f"openblas {k}" + (", 1 thread" if i else ""): (
            k,
            {"OPENBLAS_CORETYPE": k, **({"OPENBLAS_NUM_THREADS": "1"} if i else {})},
        )
        for i, k in enumerate(_kernels(default_kernel))
    }
    if disable is not None:
        settings[f"numpy without {disable}"] = ("simd", {"NPY_DISABLE_CPU_FEATURES": disable})
    with ThreadPoolExecutor(max_workers=2) as pool:  # two cores: two probes at a time
        futures = {n: pool.submit(_run, tmp_path, d, env) for n, (d, env) in settings.items()}
        runs = {n: f.result() for n, f in futures.items()}

    # the settings took effect: >= 3 distinct BLAS kernels, and a lower SIMD level
    archs = {
        tuple(r["runtime"]["blas"][0])  # type: ignore[index]
        for r in [base, *runs.values()]
        if r["runtime"]["blas"]  # type: ignore[index]
    }
    if base["runtime"]["blas"] is not None:  # type: ignore[index]
        assert len(archs) >= 3, archs
    if disable is not None:
        simd = runs[f"numpy without {disable}"]["runtime"]["simd"]  # type: ignore[index]
        assert set(simd) < set(base["runtime"]["simd"]), simd  # type: ignore[index,arg-type]

    want = {f: (Path(str(base["out"])) / f).read_bytes() for f in FILES}
    assert all(want.values())
    for name, run in runs.items():
        for f in FILES:
            got = (Path(str(run["out"])) / f).read_bytes()
            assert got == want[f], f"{f} differs under {name}"
