"""Loading floor plans: ``builtin:NAME``, ROS ``map_server`` YAML, images and text maps.

``world.map`` names a map in one of these forms (every mistake raises `MapError`, one line):

- ``builtin:NAME``: a floor plan shipped with the package (``world/maps/NAME.txt``);
- ``PATH.txt`` / ``PATH.map``: a text map, ``#`` wall and ``.`` free, one line per row, the
  first line the top row (y = H − 1);

Cell (x, y) follows the ROS convention of `world.floorplan` (y up, image rows from the
bottom).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from vlmsearch.errors import MapError
from vlmsearch.world.floorplan import FloorPlan

__all__ = ["builtin_maps", "load_map", "parse_text_map"]

#: Largest map image or text map side, in cells (pixels).
MAX_MAP_SIDE = 4096


def builtin_maps() -> tuple[str, ...]:
    """Names of the built-in floor plans (``builtin:NAME``)."""
    folder = resources.files("vlmsearch.world").joinpath("maps")
    names = (p.name.removesuffix(".txt") for p in folder.iterdir() if p.name.endswith(".txt"))
    return tuple(sorted(names))


def parse_text_map(text: str, name: str = "text") -> FloorPlan:
    """A text map: ``#`` wall, ``.`` free, one line per row, first line the top row."""
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    while lines and not lines[-1].strip():
        lines.pop()
    lines = [ln for ln in lines if not ln.startswith(";")]  # ';' starts a comment line
    if not lines:
        raise MapError(f"text map {name!r} is empty")
    width = len(lines[0])
    if width == 0:
        raise MapError(f"text map {name!r}: the first row is empty")
    if len(lines) > MAX_MAP_SIDE or width > MAX_MAP_SIDE:
        raise MapError(
            f"text map {name!r} is {width}x{len(lines)}; the largest map is "
            f"{MAX_MAP_SIDE}x{MAX_MAP_SIDE}"
        )
    rows = []
    for i, ln in enumerate(lines):
        if len(ln) != width:
            raise MapError(f"text map {name!r}: row {i + 1} has {len(ln)} cells, row 1 has {width}")
        bad = set(ln) - {"#", "."}
        if bad:
            raise MapError(
                f"text map {name!r}: row {i + 1} has {''.join(sorted(bad))!r}; "
                "use '#' for a wall and '.' for free"
            )
        rows.append([c == "." for c in ln])
    grid = np.array(rows, dtype=bool)  # (rows top to bottom, columns)
    return FloorPlan(grid[::-1].T.copy(), name=name)


def load_map(spec: str) -> FloorPlan:
    """The floor plan `spec` names (see the module docstring); cached per spec and file
    modification time."""
    s = str(spec).strip()
    if not s:
        raise MapError("world.map is empty; name a map (builtin:NAME or a file)")
    if s.startswith("builtin:"):
        return _builtin(s[len("builtin:") :])
    path = Path(s).expanduser()
    try:
        stamp = path.stat().st_mtime_ns
    except OSError:
        raise MapError(f"map file {s!r} does not exist") from None
    return _load_file(str(path), stamp)


@lru_cache(maxsize=16)
def _builtin(name: str) -> FloorPlan:
    if name not in builtin_maps():
        raise MapError(f"unknown built-in map {name!r}; known: {', '.join(builtin_maps())}")
    text = resources.files("vlmsearch.world").joinpath(f"maps/{name}.txt").read_text()
    return parse_text_map(text, f"builtin:{name}")


@lru_cache(maxsize=16)
def _load_file(path: str, stamp: int) -> FloorPlan:
    suffix = Path(path).suffix.lower()
    if suffix in (".txt", ".map"):
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise MapError(f"cannot read text map {path!r}: {exc}") from None
        return parse_text_map(text, path)
    raise MapError(f"map file {path!r}: unknown kind {suffix!r} (use .yaml, .pgm, .png or .txt)")
