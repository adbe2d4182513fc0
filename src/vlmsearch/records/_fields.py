"""Field checks of the trace records (`vlmsearch.records`): a trace is untrusted input."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from vlmsearch.errors import VlmsearchError

Cell = tuple[int, int]


class TraceError(VlmsearchError, ValueError):
    """A trace is missing, corrupt, or not a vlmsearch episode trace."""


# -- field checks ------------------------------------------------------------------------------


def _num(x: Any, what: str) -> float:
    # NaN and Infinity are refused: a trace is untrusted input and no recorded value is one
    if not isinstance(x, int | float) or isinstance(x, bool) or not math.isfinite(x):
        raise TraceError(f"{what} is missing or not a finite number")
    return float(x)


def _opt_str(x: Any, what: str) -> str | None:
    if x is not None and not isinstance(x, str):
        raise TraceError(f"{what} {x!r:.40} is not a string")
    return x


def _int(x: Any, what: str) -> int:
    if not isinstance(x, int) or isinstance(x, bool):
        raise TraceError(f"{what} {x!r:.40} is not an integer")
    return x


def _opt_num(x: Any, what: str) -> float | None:
    return None if x is None else _num(x, what)


def _cell(x: Any, shape: tuple[int, int] | None, what: str) -> Cell:
    ok = (
        isinstance(x, list | tuple)
        and len(x) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in x)
    )
    if ok and shape is not None:
        ok = 0 <= x[0] < shape[0] and 0 <= x[1] < shape[1]
    if not ok:
        raise TraceError(f"{what} {x!r} is not a cell of the grid")
    return (int(x[0]), int(x[1]))


def _cells(x: Any, shape: tuple[int, int] | None, what: str) -> tuple[Cell, ...]:
    if not isinstance(x, list | tuple):
        raise TraceError(f"{what} is missing or malformed")
    return tuple(_cell(c, shape, what) for c in x)


def _dist_map(x: Any, what: str) -> dict[str, tuple[float, ...]] | None:
    if x is None:
        return None
    if not isinstance(x, dict) or not all(isinstance(v, list | tuple) for v in x.values()):
        raise TraceError(f"{what} is malformed")
    return {str(k): tuple(_num(p, what) for p in v) for k, v in x.items()}


class _NonFinite(Exception):
    pass


def _no_constant(name: str) -> Any:
    raise _NonFinite(name)


def _parse_lines(lines: Sequence[str], source: str) -> list[Any]:
    out = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line, parse_constant=_no_constant))
        except _NonFinite:
            raise TraceError(
                f"{source}: line {i} holds NaN or Infinity, which no trace value may be"
            ) from None
        except json.JSONDecodeError as exc:
            raise TraceError(f"{source}: line {i} is not valid JSON ({exc.msg})") from None
        except (ValueError, RecursionError) as exc:  # huge integers, absurd nesting
            raise TraceError(f"{source}: line {i} cannot be read ({type(exc).__name__})") from None
    return out
