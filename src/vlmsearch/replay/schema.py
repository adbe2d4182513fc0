"""Field checks for untrusted traces: every value a replay reads has its type and range checked.

Traces are shared between people, so a replay treats them as hostile input: the HTML
viewer, the GIF/MP4 and the team viewer read only what these checks have passed. A
failed check raises a one-line `TraceError` naming the field. Non-finite numbers are
refused everywhere (a legitimate trace never holds NaN or Infinity), and grids are
bounded (`MAX_SIDE`) so a crafted width cannot make a consumer allocate without limit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from vlmsearch.records import MAX_SIDE, TraceError

__all__ = [
    "MAX_SIDE",
    "MAX_TEXT",
    "boolean",
    "cell",
    "integer",
    "mapping",
    "optional",
    "probability",
    "sequence",
    "text",
    "trace_number",
]

#: Longest string field a replay shows.
MAX_TEXT = 10_000


def integer(x: Any, what: str, lo: int | None = None, hi: int | None = None) -> int:
    """`x` as an int in [lo, hi]; bools and floats are refused."""
    if not isinstance(x, int) or isinstance(x, bool):
        raise TraceError(f"{what} {_show(x)} is not an integer")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise TraceError(f"{what} {x} is not in [{_bound(lo, '-')}, {_bound(hi)}]")
    return x


def trace_number(x: Any, what: str, lo: float | None = None, hi: float | None = None) -> float:
    """`x` as a finite float in [lo, hi]."""
    if not isinstance(x, int | float) or isinstance(x, bool):
        raise TraceError(f"{what} {_show(x)} is not a number")
    v = float(x)
    if not math.isfinite(v):
        raise TraceError(f"{what} is {x}, not a finite number")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise TraceError(f"{what} {v:g} is not in [{_bound(lo, '-')}, {_bound(hi)}]")
    return v


#: Rounding slack on a probability: a normalized float sum may land a hair past 1.
_P_SLACK = 1e-9


def probability(x: Any, what: str) -> float:
    """`x` as a number in [0, 1] (up to float rounding)."""
    return trace_number(x, what, -_P_SLACK, 1.0 + _P_SLACK)


def text(x: Any, what: str) -> str:
    if not isinstance(x, str):
        raise TraceError(f"{what} {_show(x)} is not a string")
    if len(x) > MAX_TEXT:
        raise TraceError(f"{what} is longer than {MAX_TEXT} characters")
    return x


def boolean(x: Any, what: str) -> bool:
    if not isinstance(x, bool):
        raise TraceError(f"{what} {_show(x)} is not true or false")
    return x


def mapping(x: Any, what: str) -> dict[str, Any]:
    if not isinstance(x, dict):
        raise TraceError(f"{what} is not an object")
    return x


def sequence(x: Any, what: str, max_len: int | None = None) -> list[Any]:
    if not isinstance(x, list | tuple):
        raise TraceError(f"{what} is not a list")
    if max_len is not None and len(x) > max_len:
        raise TraceError(f"{what} has {len(x)} entries, more than {max_len}")
    return list(x)


def cell(x: Any, what: str, shape: tuple[int, int]) -> tuple[int, int]:
    """`x` as a cell [x, y] of a `shape` = (width, height) grid."""
    ok = (
        isinstance(x, list | tuple)
        and len(x) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in x)
        and 0 <= x[0] < shape[0]
        and 0 <= x[1] < shape[1]
    )
    if not ok:
        raise TraceError(f"{what} {_show(x)} is not a cell of the {shape[0]}x{shape[1]} grid")
    return (int(x[0]), int(x[1]))


def optional(d: Mapping[str, Any], key: str, check: Any, what: str, *args: Any) -> Any:
    """`check(d[key], what, *args)` when `key` is present and not None, else None."""
    v = d.get(key)
    return None if v is None else check(v, what, *args)


def _bound(b: float | None, sign: str = "") -> str:
    return f"{sign}inf" if b is None else f"{b:g}"


def _show(x: Any) -> str:
    r = repr(x)
    return r if len(r) <= 40 else r[:37] + "..."
