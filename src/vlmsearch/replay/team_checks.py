"""The one validator of a team trace, and its file reader.

A team trace is a versioned trace (`vlmsearch.records`, version 3: the robots dimension);
`read_team_trace` reads one into the team viewer's layout (`records.team_view`), and reads
an older unversioned file (``vlmsearch-team-trace``, written before version 3) as it is.

`check_team_trace` runs inside every consumer of a team trace — the team viewer, the team
GIF (`replay.team._data`) and `read_team_trace` — so each reads only what it passed: the
grid (bounded by `schema.MAX_SIDE`), the sensor radius, the robots' starts, the ground
truth, the result fields the title shows, and per step every robot's cell and path, the
occupancy map's exact size, the entropies and the identity posterior (cells on the grid,
π in [0, 1]). On a map (the header's ``map``, `records.decode_map`: digest checked) the
grid is the map's and every start, robot cell, path cell, queried and posterior cell must
be free. A trace is untrusted input; a failed check is one `TraceError` line.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vlmsearch.records import (
    MAX_SIDE,
    MAX_TRACE_BYTES,
    TRACE_FORMAT,
    TraceError,
    decode_map,
    read_trace,
)
from vlmsearch.records.team_view import TEAM_FORMAT, team_view
from vlmsearch.replay.episode_checks import check_on_free, check_scenario
from vlmsearch.replay.schema import (
    boolean,
    cell,
    integer,
    mapping,
    optional,
    probability,
    sequence,
    text,
    trace_number,
)
from vlmsearch.util import read_user_text
from vlmsearch.world.floorplan import FloorPlan

__all__ = [
    "check_team_trace",
    "is_team_trace",
    "read_team_trace",
    "team_floor_plan",
]

#: A team header line holds the preset, the starts and the scenario: a few kB.
_MAX_HEADER_BYTES = 16 << 20


def check_team_trace(header: Any, steps: Any) -> tuple[int, int]:
    """Check a team trace's header and steps; returns the grid (W, H)."""
    try:
        shape, k = _check_header(mapping(header, "the header"))
        plan = team_floor_plan(header)
    except TraceError as exc:
        raise TraceError(f"line 1: {exc}") from None
    if not sequence(steps, "steps"):
        raise TraceError("a team trace without steps")
    for n, s in enumerate(steps):
        try:
            _check_step(mapping(s, "the step"), shape, k)
            if plan is not None:
                _check_free(s, plan)
        except TraceError as exc:
            raise TraceError(f"line {n + 2}: {exc}") from None
    return shape


def team_floor_plan(header: Mapping[str, Any]) -> FloorPlan | None:
    """The floor plan of a team trace's header (its ``map``, checked); None: the open grid."""
    entry = header.get("map")
    return None if entry is None else decode_map(entry, MAX_SIDE)


def _check_free(s: Mapping[str, Any], plan: FloorPlan) -> None:
    check_on_free(plan, s["positions"], "a robot position")
    for p in s["paths"]:
        check_on_free(plan, p or [], "a path cell")
    for q in s.get("queries") or []:
        check_on_free(plan, q, "a queried cell")
    check_on_free(plan, [e[0] for e in s["posterior"]], "a posterior cell")


def _check_header(h: Mapping[str, Any]) -> tuple[tuple[int, int], int]:
    if h.get("format", TEAM_FORMAT) != TEAM_FORMAT:
        raise TraceError(f"format {h.get('format')!r:.40} is not a team trace")
    preset = mapping(h.get("preset"), "preset")
    optional(preset, "name", text, "preset.name")
    truth = mapping(h.get("scenario"), "scenario")
    w = integer(truth.get("width"), "scenario.width", 1, MAX_SIDE)
    hh = integer(truth.get("height"), "scenario.height", 1, MAX_SIDE)
    shape, n_cells = (w, hh), w * hh
    world = mapping(preset.get("world"), "preset.world")
    plan = team_floor_plan(h)
    if plan is not None and plan.shape != shape:
        raise TraceError(f"map shape {list(plan.shape)} is not the scenario's grid")
    for key, side in (("width", w), ("height", hh)):
        given = world.get(key)
        # on a map the grid is the map's, whatever the preset says
        if given is not None and integer(given, f"preset.world.{key}") != side and plan is None:
            raise TraceError(f"preset.world.{key} {world[key]} is not the scenario's grid")
    integer(world.get("n_candidates"), "preset.world.n_candidates", 1, n_cells)
    sensor = mapping(preset.get("sensor"), "preset.sensor")
    integer(sensor.get("radius"), "preset.sensor.radius", 0, MAX_SIDE)
    check_scenario(truth, shape, n_cells)
    optional(h, "seed", integer, "seed")
    optional(h, "planner", text, "planner")
    starts = sequence(h.get("starts"), "starts", n_cells)
    if not starts:
        raise TraceError("starts: a team has at least one robot")
    for c in starts:
        cell(c, "a start", shape)
    check_on_free(plan, starts, "a start")
    check_on_free(plan, [[c["x"], c["y"]] for c in truth["candidates"]], "a scenario candidate")
    res = mapping(h.get("result", {}), "result")
    for key in ("sharing", "planning"):
        optional(res, key, text, f"result.{key}")
    for key in ("converged", "correct"):
        optional(res, key, boolean, f"result.{key}")
    optional(res, "steps", integer, "result.steps", 0)
    return shape, len(starts)


def _check_step(s: Mapping[str, Any], shape: tuple[int, int], k: int) -> None:
    integer(s.get("step"), "step", 0)
    n_cells = shape[0] * shape[1]
    positions = sequence(s.get("positions"), "positions")
    paths = sequence(s.get("paths"), "paths")
    if len(positions) != k or len(paths) != k:
        raise TraceError(f"not one position and path per robot ({k} robots)")
    for c in positions:
        cell(c, "a robot position", shape)
    for p in paths:
        for c in sequence([] if p is None else p, "a robot path", 64):
            cell(c, "a path cell", shape)
    if s.get("queries") is not None:
        for q in sequence(s["queries"], "queries", k):
            for c in sequence(q, "a robot's queries", n_cells):
                cell(c, "a queried cell", shape)
    occ = text_blob(s.get("occupancy"), "occupancy", 2 * n_cells)
    try:
        size = len(base64.b64decode(occ, validate=True))
    except (binascii.Error, ValueError):
        size = -1
    if size != 2 * n_cells:
        raise TraceError(f"the occupancy map is not {shape[0]}x{shape[1]} uint16")
    trace_number(s.get("H_sp"), "H_sp", 0.0)
    trace_number(s.get("H_sem"), "H_sem", 0.0)
    for e in sequence(s.get("posterior"), "posterior", n_cells):
        entry = sequence(e, "a posterior entry")
        if len(entry) != 2:
            raise TraceError("a posterior entry is not [cell, pi]")
        cell(entry[0], "a posterior cell", shape)
        probability(entry[1], "a posterior pi")
    probability(s.get("pi_empty"), "pi_empty")
    integer(s.get("vlm_queries"), "vlm_queries", 0)


def text_blob(x: Any, what: str, n_bytes: int) -> str:
    """A base64 string for `n_bytes` bytes (its length checked before it is decoded)."""
    if not isinstance(x, str) or len(x) != 4 * -(-n_bytes // 3):
        raise TraceError(f"the {what} map is missing or not the grid's size")
    return x


def is_team_trace(path: Path | str) -> bool:
    """Whether `path` is a regular file whose first line is a team trace header."""
    p = Path(path)
    try:
        if not p.is_file():  # a FIFO or a device is never read (it could block or not end)
            return False
        with p.open("rb") as fh:
            first = fh.readline(_MAX_HEADER_BYTES)
        head = json.loads(first.decode("utf-8") or "{}")
    except (OSError, ValueError, RecursionError):
        return False
    if not isinstance(head, dict):
        return False
    robots = head.get("robots", 1)
    versioned = head.get("format") == TRACE_FORMAT and isinstance(robots, int) and robots > 1
    return versioned or head.get("format") == TEAM_FORMAT


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number a trace may hold")


def read_team_trace(path: Path | str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(header, steps) of a checked team trace, in the team viewer's layout (a versioned
    trace through `records.team_view`, an unversioned one as it is); a bad file raises
    one-line `TraceError`."""
    p = Path(path)
    if _first_format(p) == TRACE_FORMAT:
        try:
            header, view = team_view(read_trace(p))
        except TraceError as exc:
            msg = str(exc)
            raise TraceError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None
        try:
            check_team_trace(header, view)
        except TraceError as exc:
            raise TraceError(f"{p}: {exc}") from None
        return header, view
    text = read_user_text(p, "trace file", TraceError, max_bytes=MAX_TRACE_BYTES)
    try:
        lines = text.splitlines()
        if not lines:
            raise ValueError("the file is empty")
        records = [json.loads(x, parse_constant=_no_constant) for x in lines if x.strip()]
    except (OSError, ValueError, RecursionError) as exc:
        raise TraceError(f"{p}: not a readable team trace ({_short(exc)})") from None
    header, steps = records[0], records[1:]
    try:
        check_team_trace(header, steps)
    except TraceError as exc:
        raise TraceError(f"{p}: {exc}") from None
    return header, steps


def _first_format(p: Path) -> Any:
    """The ``format`` of a file's first line (None where it has none or is unreadable)."""
    try:
        if not p.is_file():  # a FIFO or a device is never read here
            return None
        with p.open("rb") as fh:
            head = json.loads(fh.readline(_MAX_HEADER_BYTES).decode("utf-8") or "{}")
    except (OSError, ValueError, RecursionError):
        return None
    return head.get("format") if isinstance(head, dict) else None


def _short(exc: BaseException) -> str:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return msg if len(msg) <= 120 else msg[:117] + "..."
