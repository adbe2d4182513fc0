"""Checks the commands run before any work: output paths, seeds, numbers, worker counts.

Each failure is the one-line usage error (`cli.fail`, exit 2) naming the flag, raised before
a file is written or a query is sent, so a mistake never leaves a half-made folder behind.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import typer

from vlmsearch.cli import fail
from vlmsearch.config import SEED_MAX

__all__ = [
    "check_cache",
    "check_out_dir",
    "check_out_file",
    "check_seed_range",
    "check_workers",
    "number",
    "seed_option",
]


def seed_option(default: int = 0, help: str = "Seed.") -> Any:
    """A ``--seed`` option in [0, `SEED_MAX`] (a negative or huge seed is a usage error)."""
    return typer.Option(default, "--seed", min=0, max=SEED_MAX, help=help)


def check_seed_range(seed: int, n: int, flag: str = "--seed") -> None:
    """Fail unless the `n` seeds ``seed .. seed + n - 1`` all fit in `SEED_MAX`."""
    if seed + max(n, 1) - 1 > SEED_MAX:
        fail(f"{flag} {seed} + {n} trials exceeds the largest seed {SEED_MAX}")


def number(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Callable[[float | None], float | None]:
    """A typer callback: the value must be a finite number in the given range.

    Used instead of ``min=``/``max=``, which let NaN through with a misleading message.
    """
    left, right = "(" if lo_open else "[", ")" if hi_open else "]"
    span = (
        f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"
    )

    def check(value: float | None) -> float | None:
        if value is None:
            return value
        ok = math.isfinite(value)
        if ok and lo is not None:
            ok = value > lo if lo_open else value >= lo
        if ok and hi is not None:
            ok = value < hi if hi_open else value <= hi
        if not ok:
            raise typer.BadParameter(f"{value:g} is not a number in {span}")
        return value

    return check


def _probe(folder: Path, flag: str, path: Path) -> None:
    """Fail unless `folder` exists as a writable folder or can be made one; create nothing.

    The nearest existing ancestor must be a folder we can create a file in (tested with a
    temporary file, removed at once), so a mistake leaves no empty folder behind.
    """
    probe_dir = folder if str(folder) else Path(".")
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if probe_dir.exists() and not probe_dir.is_dir():
        fail(f"{flag} {str(path)!r}: {str(probe_dir)!r} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        fail(f"{flag} {str(path)!r}: cannot write there ({exc.strerror or exc})")


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """`path` is (or can become) a folder we can write into; else fail naming `flag`."""
    if path.exists() and not path.is_dir():
        fail(f"{flag} {str(path)!r} exists and is not a folder")
    _probe(path, flag, path)


def check_out_file(
    path: Path | None, flag: str = "--out", suffixes: Sequence[str] | None = None
) -> None:
    """`path` (if given) can be written as a file: not a folder, right suffix, writable folder."""
    if path is None:
        return
    if suffixes is not None and path.suffix.lower() not in suffixes:
        fail(f"{flag} {str(path)!r}: the file must end in {' or '.join(suffixes)}")
    if path.is_dir():
        fail(f"{flag} {str(path)!r} is a folder; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        fail(f"{flag} {str(path)!r}: the file is not writable")
    _probe(path.parent, flag, path)


def check_cache(path: Path | None, flag: str = "--cache") -> None:
    """`path` (if given) is one of our response caches, or a new file we can create."""
    if path is None:
        return
    from vlmsearch.vlm.cache import check_cache_file

    if path.is_dir():
        fail(f"{flag} {str(path)!r} is a folder; give a .sqlite file name")
    if not path.exists():
        check_out_file(path, flag)
        return
    check_cache_file(path)  # ConfigError (exit 2) unless the file is ours


def check_workers(workers: int | None, n_tasks: int | None = None) -> int | None:
    """Warn (stderr) when `workers` exceeds the CPU cores; the executors cap it at the tasks."""
    cores = os.cpu_count() or 1
    if workers is not None and workers > cores:
        typer.echo(
            f"vlmsearch: warning: --workers {workers} is more than the {cores} CPU cores; "
            "extra processes only add overhead",
            err=True,
        )
    if workers is not None and n_tasks is not None:
        return max(1, min(workers, n_tasks))
    return workers
