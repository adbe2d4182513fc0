"""Start-up time of `vlmsearch --help` against `python -c "import typer"` (issue 26 target: <= 4x).

Each command runs in a fresh interpreter (what a user waits for at the prompt); the median
of --runs runs is reported for both, then the ratio. Run from the repository root:

    .venv/bin/python benchmarks/cli_startup.py [--runs 15] [--src OTHER_CHECKOUT/src]

`--src` measures another source tree (e.g. a checkout of the commit before) on the same
machine, in the same minute, for a before/after pair.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: name -> argv after the interpreter; `-m vlmsearch` is what the console script runs.
COMMANDS = {
    "import typer": ["-c", "import typer"],
    "vlmsearch --help": ["-m", "vlmsearch", "--help"],
    "vlmsearch study --help": ["-m", "vlmsearch", "study", "--help"],
}


def _once(argv: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def _works(argv: list[str], env: dict[str, str]) -> bool:
    """Whether the command exits 0 (a checkout before the grouped CLI has no `study`)."""
    return subprocess.run([sys.executable, *argv], env=env, capture_output=True).returncode == 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="Runs per command (median reported).")
    ap.add_argument("--src", type=Path, default=SRC, help="Source tree to measure.")
    args = ap.parse_args()
    env = {**os.environ, "PYTHONPATH": f"{args.src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env["PYTHONDONTWRITEBYTECODE"] = "0"  # bytecode caches as a user has them
    names = []
    for name, argv in COMMANDS.items():
        if _works(argv, env):  # also warms the file cache and writes the bytecode
            names.append(name)
        else:
            print(f"{name}: not available here, skipped")
    # interleaved rounds: a load spike from elsewhere hits every command alike
    times: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(args.runs):
        for name in names:
            times[name].append(_once(COMMANDS[name], env))
    medians = {n: statistics.median(t) for n, t in times.items()}
    print(
        f"{args.src}: python {platform.python_version()} on {platform.machine()}, {args.runs} runs"
    )
    base = medians["import typer"]
    for name, t in medians.items():
        print(f"{name:<24} {t * 1e3:8.1f} ms  {t / base:5.2f}x import typer")


if __name__ == "__main__":
    main()
