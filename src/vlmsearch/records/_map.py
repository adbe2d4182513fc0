"""The floor plan in a trace header (``map``): a replay draws the walls without the map file.

An episode on a map (``world.map``) records the plan it ran on (`map_entry` of
`Task.floor_plan`, even a map without a wall: the trace's grid is the map's, not the
preset's width and height); the open grid records nothing (its traces keep their bytes).
The entry is

    {"name", "shape": [W, H], "resolution", "origin": [x, y, yaw], "digest",
     "encoding": MAP_ENCODING, "free": "<base64>"}

``free`` holds the (W, H) free-cell array ``free[x, y]`` bit-packed in x-major order (cell
(x, y) is bit x·H + y, most significant bit first, `numpy.packbits`): 450 bytes of base64
for a 60×60 plan. ``digest`` is `FloorPlan.digest` (sha256 of the shape, the free cells and
the resolution); `decode_map` recomputes it, so a trace whose walls were edited is refused.
A trace is untrusted input: every field is checked and a failure is one `TraceError` line.
"""

from __future__ import annotations

import base64
import binascii
import math
from typing import Any

import numpy as np

from vlmsearch.errors import MapError
from vlmsearch.records._fields import TraceError
from vlmsearch.world.floorplan import FloorPlan

#: Published by `vlmsearch.records` (their one home).
__all__: list[str] = []

#: How `map_entry`'s ``free`` is stored.
MAP_ENCODING = "base64 of numpy.packbits of free[x, y], x-major (bit x*H + y), MSB first"

#: Longest map name a trace may carry (a path or ``builtin:NAME``).
_MAX_NAME = 4096


def map_entry(plan: FloorPlan | None) -> dict[str, Any] | None:
    """The header's ``map`` for an episode on `plan`; None for no plan (the open grid)."""
    if plan is None:
        return None
    w, h = plan.shape
    return {
        "name": plan.name,
        "shape": [w, h],
        "resolution": plan.resolution,
        "origin": list(plan.origin),
        "digest": plan.digest,
        "encoding": MAP_ENCODING,
        "free": base64.b64encode(np.packbits(plan.free, axis=None).tobytes()).decode("ascii"),
    }


def decode_map(entry: Any, max_side: int) -> FloorPlan:
    """The `FloorPlan` a header's ``map`` entry holds, every field checked (module doc)."""
    if not isinstance(entry, dict):
        raise TraceError("the header's map is not an object")
    shape = entry.get("shape")
    if not (
        isinstance(shape, list)
        and len(shape) == 2
        and all(
            isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= max_side for v in shape
        )
    ):
        raise TraceError(f"map shape {shape!r:.40} is not two integers in [1, {max_side}]")
    w, h = int(shape[0]), int(shape[1])
    enc = entry.get("encoding", MAP_ENCODING)
    if enc != MAP_ENCODING:
        raise TraceError(f"map encoding {enc!r:.60} is not {MAP_ENCODING!r}")
    n_bytes = -(-w * h // 8)
    free = entry.get("free")
    # the length is checked before decoding: a crafted string never makes a large buffer
    if not isinstance(free, str) or len(free) != 4 * -(-n_bytes // 3):
        raise TraceError(f"map free cells are missing or not {w}x{h} bits")
    try:
        raw = np.frombuffer(base64.b64decode(free, validate=True), dtype=np.uint8)
    except (binascii.Error, ValueError):
        raise TraceError("map free cells are not base64") from None
    if raw.size != n_bytes:
        raise TraceError(f"map free cells are not {w}x{h} bits")
    bits = np.unpackbits(raw)
    if bits[w * h :].any():
        raise TraceError("map free cells have stray bits past the last cell")
    name = entry.get("name", "")
    if not isinstance(name, str) or len(name) > _MAX_NAME:
        raise TraceError("map name is not a string (or is too long)")
    resolution = entry.get("resolution", 1.0)
    origin = entry.get("origin", [0.0, 0.0, 0.0])
    if not _finite_number(resolution) or resolution <= 0:
        raise TraceError(f"map resolution {resolution!r:.40} is not a positive number")
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(_finite_number, origin))):
        raise TraceError(f"map origin {origin!r:.60} is not three finite numbers")
    try:
        plan = FloorPlan(
            bits[: w * h].reshape(w, h).astype(bool),
            float(resolution),
            (float(origin[0]), float(origin[1]), float(origin[2])),
            name,
        )
    except MapError as exc:
        raise TraceError(f"map: {exc}") from None
    if entry.get("digest") != plan.digest:
        raise TraceError("map digest does not match its free cells (the walls were changed)")
    if plan.n_free == 0:
        raise TraceError("map has no free cell")
    return plan


def _finite_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
