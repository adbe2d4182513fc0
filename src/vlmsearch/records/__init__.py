"""Typed, versioned trace records: what an episode recorder writes and a replay reads.

A trace file is JSON Lines: one `TraceHeader` (``type: header``), then one `StepRecord`
(``type: step``) per step t = 0..T, the state after t moves. Each record is a frozen
dataclass with ``to_dict()`` (the JSON object written) and ``from_dict()`` (which
validates and raises a one-line `TraceError`). Version history of the JSON layout:

- 1: positions, detections, queries (cell, distributions), entropies, posterior, plan;
- 2: + the occupancy map (`OCCUPANCY_ENCODING`), image digests, reliability weights,
  fused beliefs and the ``task`` header (what the agent was told); a query's ``distance``
  (robot to object, for distance blur) was added within version 2 and reads as 0 when absent.

- 3: + the robots dimension of a team (K > 1): the header's ``robots`` (K) and ``team``
  (sharing, planning, query budget, start cells), each step's ``robots`` (every robot's
  cell, detections, chosen path and move: `RobotRecord`) and each query's ``robot``; the
  step's own position, detections, path and move are robot 0's, its queries every robot's,
  its beliefs those of the belief that declared (or robot 0's). A one-robot trace has no
  robots dimension and is written as version 2 (its layout unchanged).

Within versions 2 and 3, the header's ``map`` (`records._map`) carries the floor plan of an
episode on a map (``world.map``): its free cells, resolution, origin and digest, so a replay
draws the walls without the map file. The open grid writes no ``map`` (its bytes unchanged);
a trace without one is an open-grid episode, and its grid is the preset's.

Within versions 2 and 3, each step of a 3D episode (``world.engine=miniworld``) carries
``first_person`` (`FirstPersonRecord`): the panorama the robot took there as one JPEG (the V
views side by side), the detector's boxes and the camera's crops of that step (PNG), so a
replay shows what the robot and the VLM saw without the 3D engine. Grid steps write no
``first_person``.

Every version loads; fields a version lacks are None (a missing query distance is 0).
`TRACE_VERSION` is the newest, what a team trace is written as.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.records._fields import (
    TraceError,
    _cell,
    _cells,
    _dist_map,
    _int,
    _num,
    _opt_num,
    _opt_str,
    _parse_lines,
)
from vlmsearch.records._map import MAP_ENCODING, decode_map, map_entry
from vlmsearch.util import read_user_text
from vlmsearch.world.floorplan import FloorPlan

__all__ = [
    "MAP_ENCODING",
    "MAX_SIDE",
    "MAX_TRACE_BYTES",
    "OCCUPANCY_ENCODING",
    "SINGLE_TRACE_VERSION",
    "TRACE_FORMAT",
    "TRACE_SUFFIXES",
    "TRACE_VERSION",
    "FirstPersonRecord",
    "PosteriorRecord",
    "QueryRecord",
    "RobotRecord",
    "StepRecord",
    "Trace",
    "TraceError",
    "TraceHeader",
    "decode_image",
    "decode_map",
    "decode_occupancy",
    "encode_image",
    "encode_occupancy",
    "map_entry",
    "read_trace",
]

TRACE_FORMAT = "vlmsearch.trace"
TRACE_VERSION = 3
#: The version a one-robot trace is written as (it has no robots dimension).
SINGLE_TRACE_VERSION = 2
#: How `StepRecord.occupancy` is stored.
OCCUPANCY_ENCODING = "base64 of uint16 little-endian round(65535 p), rows y = 0..H-1, columns x"
#: File suffixes a trace file may have.
TRACE_SUFFIXES = (".jsonl",)
#: Largest grid side a trace may have: a crafted width must not make a replay allocate
#: without bound (the viewers and the GIFs shrink their cells to fit).
MAX_SIDE = 1000

Cell = tuple[int, int]


def encode_occupancy(p: np.ndarray) -> str:
    """A (W, H) occupancy map ``p[x, y]`` as `OCCUPANCY_ENCODING` (precision 1.5e-5)."""
    q = np.rint(np.clip(np.asarray(p, dtype=np.float64).T, 0.0, 1.0) * 65535.0)
    return base64.b64encode(q.astype("<u2").tobytes()).decode("ascii")


def decode_occupancy(text: str, shape: tuple[int, int]) -> np.ndarray:
    """`encode_occupancy`'s inverse as an (H, W) array (row y, column x)."""
    w, h = shape
    raw = np.frombuffer(base64.b64decode(text), dtype="<u2")
    return raw.reshape(h, w).astype(np.float64) / 65535.0


# -- records -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class QueryRecord:
    """One VLM query at a step: the view, the answer and what it did to the belief."""

    cell: Cell
    query_index: int = 0
    blur: float | None = None
    quality: float | None = None
    distributions: dict[str, tuple[float, ...]] | None = None
    error: str | None = None
    vlm_seed: int | None = None
    image_sha256: str | None = None
    weights: dict[str, float] | None = None
    fused: dict[str, tuple[float, ...]] | None = None
    #: Chebyshev distance from the robot to the object at the view (0 in older traces).
    distance: int = 0
    #: The robot that asked (version 3, a team; None: a one-robot trace).
    robot: int | None = None

    def to_dict(self) -> dict[str, Any]:
        def lists(d: dict[str, tuple[float, ...]] | None) -> dict[str, list[float]] | None:
            return None if d is None else {k: list(v) for k, v in d.items()}

        return {
            "cell": [self.cell[0], self.cell[1]],
            "query_index": self.query_index,
            "blur": self.blur,
            "quality": self.quality,
            "distributions": lists(self.distributions),
            "error": self.error,
            "vlm_seed": self.vlm_seed,
            "image_sha256": self.image_sha256,
            "weights": None if self.weights is None else dict(self.weights),
            "fused": lists(self.fused),
            "distance": self.distance,
        } | ({} if self.robot is None else {"robot": self.robot})

    @classmethod
    def from_dict(cls, d: Any, shape: tuple[int, int] | None = None) -> QueryRecord:
        if not isinstance(d, dict):
            raise TraceError("queries are missing or malformed")
        weights = d.get("weights")
        if weights is not None and not isinstance(weights, dict):
            raise TraceError("query weights are malformed")
        qi = d.get("query_index", 0)
        if not isinstance(qi, int) or isinstance(qi, bool) or qi < 0:
            raise TraceError(f"query_index {qi!r} is not a non-negative integer")
        dist = d.get("distance", 0)
        if not isinstance(dist, int) or isinstance(dist, bool) or dist < 0:
            raise TraceError(f"query distance {dist!r} is not a non-negative integer")
        return cls(
            cell=_cell(d.get("cell"), shape, "queries: cell"),
            query_index=qi,
            blur=_opt_num(d.get("blur"), "query blur"),
            quality=_opt_num(d.get("quality"), "query quality"),
            distributions=_dist_map(d.get("distributions"), "query distributions"),
            error=_opt_str(d.get("error"), "query error"),
            vlm_seed=None if d.get("vlm_seed") is None else _int(d["vlm_seed"], "query vlm_seed"),
            image_sha256=_opt_str(d.get("image_sha256"), "query image_sha256"),
            weights=None
            if weights is None
            else {str(k): _num(v, "query weight") for k, v in weights.items()},
            fused=_dist_map(d.get("fused"), "query fused belief"),
            distance=dist,
            robot=None if d.get("robot") is None else _int(d["robot"], "query robot"),
        )


@dataclass(frozen=True)
class PosteriorRecord:
    """The eq. 10–11 identity posterior: π per candidate (by cell) and π(∅)."""

    candidates: tuple[tuple[Cell, float], ...]
    undiscovered: float

    @property
    def max_pi(self) -> float:
        return max((p for _, p in self.candidates), default=0.0)

    def top(self) -> tuple[Cell, float] | None:
        """The candidate with the largest π (first on ties), or None."""
        return max(self.candidates, key=lambda c: c[1]) if self.candidates else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "candidates": [{"cell": [c[0], c[1]], "pi": p} for c, p in self.candidates],
            "undiscovered": self.undiscovered,
        }

    @classmethod
    def from_dict(cls, d: Any, shape: tuple[int, int] | None = None) -> PosteriorRecord:
        if not (isinstance(d, dict) and isinstance(d.get("candidates"), list)):
            raise TraceError("the identity posterior is missing or malformed")
        try:
            cands = tuple(
                (_cell(c["cell"], shape, "posterior cell"), _num(c["pi"], "posterior pi"))
                for c in d["candidates"]
            )
            pi0 = _num(d.get("undiscovered"), "posterior undiscovered")
        except (TypeError, KeyError, TraceError):
            raise TraceError("the identity posterior is missing or malformed") from None
        return cls(cands, pi0)


@dataclass(frozen=True)
class RobotRecord:
    """One robot of a team at a step (version 3): its cell, detections, path and move."""

    position: Cell
    detections: tuple[Cell, ...] = ()
    path: tuple[Cell, ...] | None = None
    move: Cell | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "position": [self.position[0], self.position[1]],
            "detections": [[x, y] for x, y in self.detections],
            "path": None if self.path is None else [[x, y] for x, y in self.path],
            "move": None if self.move is None else [self.move[0], self.move[1]],
        }

    @classmethod
    def from_dict(cls, d: Any, shape: tuple[int, int]) -> RobotRecord:
        if not isinstance(d, dict):
            raise TraceError("a robot record is malformed")
        path, move = d.get("path"), d.get("move")
        return cls(
            position=_cell(d.get("position"), shape, "a robot position"),
            detections=_cells(d.get("detections", []), shape, "a robot detection"),
            path=None if path is None else _cells(path, shape, "a robot path"),
            move=None if move is None else _cell(move, None, "a robot move"),
        )


#: Largest panorama a trace may carry (views x width, height, in pixels).
MAX_PANORAMA_PIXELS = 12 * 1280 * 1280


def encode_image(rgb: np.ndarray, fmt: str = "PNG") -> str:
    """An (H, W, 3) uint8 image as base64 text: PNG (lossless: the VLM's crops, checked by
    digest) or JPEG (quality 80: a panorama, shown only)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8))
    img.save(buf, format=fmt, **({"quality": 80} if fmt == "JPEG" else {}))
    return base64.b64encode(buf.getvalue()).decode("ascii")


def decode_image(text: str, size: tuple[int, int], what: str) -> np.ndarray:
    """The (H, W, 3) uint8 image of base64 `text` (PNG or JPEG) of `size` = (W, H);
    `TraceError` when it does not decode to an RGB image of that size."""
    import io

    from PIL import Image

    if size[0] * size[1] > MAX_PANORAMA_PIXELS:
        raise TraceError(f"{what} is too large")
    try:
        with Image.open(io.BytesIO(base64.b64decode(text))) as img:
            ok = img.size == size and img.mode == "RGB" and img.format in ("PNG", "JPEG")
            pixels = np.asarray(img, dtype=np.uint8) if ok else None
    except (OSError, ValueError, Image.DecompressionBombError):
        raise TraceError(f"{what} does not decode") from None
    if pixels is None:
        raise TraceError(f"{what} is not a {size[0]}x{size[1]} RGB PNG or JPEG")
    return pixels


def _b64(x: Any, what: str) -> str:
    if not isinstance(x, str):
        raise TraceError(f"{what} is not text")
    try:
        base64.b64decode(x, validate=True)
    except ValueError:
        raise TraceError(f"{what} is not base64") from None
    return x


Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class FirstPersonRecord:
    """A 3D step (the module doc): `jpeg` the base64 JPEG of robot 0's `views` views of
    `width` x `height` side by side (for display), `boxes` the detector's boxes that step,
    each ``(view, (x0, y0, x1, y1), cell, is_object)`` (pixels of its view, the cell it was
    placed in, and whether a real object made it: False is a false alarm, evaluation side as
    the trace's scenario is), and `crops` the camera's images of that step, each
    ``(object cell, base64 PNG)``: the VLM's images, lossless, so a replay shows them
    exactly (checked against each query's digest)."""

    views: int
    width: int
    height: int
    jpeg: str
    boxes: tuple[tuple[int, Box, Cell, bool], ...] = ()
    crops: tuple[tuple[Cell, str], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "views": self.views,
            "width": self.width,
            "height": self.height,
            "jpeg": self.jpeg,
            "boxes": [
                {"view": v, "box": list(b), "cell": [c[0], c[1]], "object": o}
                for v, b, c, o in self.boxes
            ],
            "crops": [{"cell": [c[0], c[1]], "png": png} for c, png in self.crops],
        }

    @classmethod
    def from_dict(cls, d: Any, shape: tuple[int, int]) -> FirstPersonRecord:
        if not isinstance(d, dict):
            raise TraceError("first_person is malformed")
        views, width, height = (
            _int(d.get(k), f"first_person {k}") for k in ("views", "width", "height")
        )
        if not (1 <= views <= 12 and 1 <= width <= 1280 and 1 <= height <= 1280):
            raise TraceError(f"first_person panorama {views} x {width} x {height} is out of range")
        jpeg = _b64(d.get("jpeg"), "first_person jpeg")
        boxes, crops = d.get("boxes"), d.get("crops", [])
        if not isinstance(boxes, list) or not isinstance(crops, list):
            raise TraceError("first_person boxes or crops are malformed")
        out = []
        for b in boxes:
            if not isinstance(b, dict) or not isinstance(b.get("box"), list) or len(b["box"]) != 4:
                raise TraceError("a first_person box is malformed")
            view = _int(b.get("view"), "a first_person box's view")
            if not 0 <= view < views:
                raise TraceError(f"a first_person box's view {view} is not in [0, {views})")
            x0, y0, x1, y1 = (_num(v, "a first_person box edge") for v in b["box"])
            if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
                raise TraceError("a first_person box is not inside its view")
            is_object = b.get("object")
            if not isinstance(is_object, bool):
                raise TraceError("a first_person box's object flag is not a boolean")
            cell = _cell(b.get("cell"), shape, "a first_person box's cell")
            out.append((view, (x0, y0, x1, y1), cell, is_object))
        cr = []
        for c in crops:
            if not isinstance(c, dict):
                raise TraceError("a first_person crop is malformed")
            cell = _cell(c.get("cell"), shape, "a first_person crop's cell")
            cr.append((cell, _b64(c.get("png"), "a first_person crop's png")))
        return cls(views, width, height, jpeg, tuple(out), tuple(cr))

    def rgb(self) -> np.ndarray:
        """The decoded (V, H, W, 3) uint8 panorama (JPEG: for display, not exact)."""
        v, h, w = self.views, self.height, self.width
        strip = decode_image(self.jpeg, (v * w, h), "first_person jpeg")
        return np.ascontiguousarray(strip.reshape(h, v, w, 3).transpose(1, 0, 2, 3))


@dataclass(frozen=True)
class StepRecord:
    """The state after `step` moves, and the plan chosen from there (None on the last)."""

    step: int
    position: Cell
    H_sp: float
    H_sem: float
    posterior: PosteriorRecord
    detections: tuple[Cell, ...] = ()
    object_cells: tuple[Cell, ...] = ()
    queries: tuple[QueryRecord, ...] = ()
    occupancy: str | None = None
    path: tuple[Cell, ...] | None = None
    move: Cell | None = None
    I_sp: float | None = None
    I_sem: float | None = None
    score: float | None = None
    plan_ms: float | None = None
    #: Every robot of a team (version 3; None: one robot).
    robots: tuple[RobotRecord, ...] | None = None
    #: The 3D world's panorama and boxes at this step (None: a grid episode, not written).
    first_person: FirstPersonRecord | None = None

    def to_dict(self) -> dict[str, Any]:
        robots = None if self.robots is None else [r.to_dict() for r in self.robots]
        fp = None if self.first_person is None else {"first_person": self.first_person.to_dict()}
        return (
            {
                "step": self.step,
                "position": [self.position[0], self.position[1]],
                "detections": [[x, y] for x, y in self.detections],
                "object_cells": [[x, y] for x, y in self.object_cells],
                "queries": [q.to_dict() for q in self.queries],
                "occupancy": self.occupancy,
                "H_sp": self.H_sp,
                "H_sem": self.H_sem,
                "posterior": self.posterior.to_dict(),
                "path": None if self.path is None else [[x, y] for x, y in self.path],
                "move": None if self.move is None else [self.move[0], self.move[1]],
                "I_sp": self.I_sp,
                "I_sem": self.I_sem,
                "score": self.score,
                "plan_ms": self.plan_ms,
            }
            | ({} if robots is None else {"robots": robots})
            | (fp or {})
        )

    @classmethod
    def from_dict(cls, d: Any, shape: tuple[int, int], t: int | None = None) -> StepRecord:
        if not isinstance(d, dict) or d.get("type", "step") != "step":
            raise TraceError("not a step record")
        if t is not None and d.get("step") != t:
            raise TraceError(f"expected step {t}, found {d.get('step')!r}")
        occ = d.get("occupancy")
        if occ is not None:
            try:
                n = len(base64.b64decode(occ, validate=True)) if isinstance(occ, str) else -1
            except ValueError:
                n = -1
            if n != 2 * shape[0] * shape[1]:
                raise TraceError(f"the occupancy map is not {shape[0]}x{shape[1]} uint16")
        queries = d.get("queries")
        if not isinstance(queries, list):
            raise TraceError("queries are missing or malformed")
        path = d.get("path")
        move = d.get("move")
        robots = d.get("robots")
        if robots is not None and not isinstance(robots, list):
            raise TraceError("robots is malformed")
        return cls(
            step=_int(d["step"], "step"),
            position=_cell(d.get("position"), shape, "position"),
            H_sp=_num(d.get("H_sp"), "H_sp"),
            H_sem=_num(d.get("H_sem"), "H_sem"),
            posterior=PosteriorRecord.from_dict(d.get("posterior"), shape),
            detections=_cells(d.get("detections", []), shape, "detection"),
            object_cells=_cells(d.get("object_cells", []), shape, "object cell"),
            queries=tuple(QueryRecord.from_dict(q, shape) for q in queries),
            occupancy=occ,
            path=None if path is None else _cells(path, shape, "the chosen path"),
            move=None if move is None else _cell(move, None, "move"),
            I_sp=_opt_num(d.get("I_sp"), "I_sp"),
            I_sem=_opt_num(d.get("I_sem"), "I_sem"),
            score=_opt_num(d.get("score"), "score"),
            plan_ms=_opt_num(d.get("plan_ms"), "plan_ms"),
            robots=None
            if robots is None
            else tuple(RobotRecord.from_dict(r, shape) for r in robots),
            first_person=None
            if d.get("first_person") is None
            else FirstPersonRecord.from_dict(d["first_person"], shape),
        )


@dataclass(frozen=True)
class TraceHeader:
    """An episode's configuration, what the agent was told, the truth and the result.

    `task` (version 2) is what the agent was told; `scenario` is the ground truth, for
    evaluation and post-hoc display only; `result` is the `EpisodeResult` as a dict.
    """

    preset: dict[str, Any]
    seed: int = 0
    planner: str = ""
    planner_params: dict[str, Any] = field(default_factory=dict)
    interface: str = ""
    observation_model: str = ""
    task: dict[str, Any] | None = None
    scenario: dict[str, Any] | None = None
    result: dict[str, Any] | None = None
    #: K robots (version 3); `team`: their sharing, planning, query budget and start cells.
    robots: int = 1
    team: dict[str, Any] | None = None
    version: int = SINGLE_TRACE_VERSION
    format: str = TRACE_FORMAT
    occupancy_encoding: str = OCCUPANCY_ENCODING
    #: The floor plan (`map_entry`; None: the open grid, nothing written).
    map: dict[str, Any] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """The grid (W, H): the map's on a map, else the preset's."""
        if self.map is not None:
            w, h = self.map["shape"]
            return int(w), int(h)
        world = self.preset["world"]
        return int(world["width"]), int(world["height"])

    @cached_property
    def floor_plan(self) -> FloorPlan | None:
        """The `FloorPlan` of `map` (checked; None on the open grid)."""
        return None if self.map is None else decode_map(self.map, MAX_SIDE)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        order = ("format", "version", "occupancy_encoding", "seed", "preset", "planner")
        out = {k: d.pop(k) for k in order}
        out.update(d)
        if self.result is None:
            out.pop("result")
        if self.robots == 1 and self.team is None:  # a one-robot trace: version 2's layout
            out.pop("robots")
            out.pop("team")
        if self.map is None:  # the open grid: no map entry, the bytes of before
            out.pop("map")
        return out

    @classmethod
    def from_dict(cls, d: Any) -> TraceHeader:
        if not isinstance(d, dict) or d.get("type", "header") != "header":
            raise TraceError("the first line is not a trace header")
        fmt = d.get("format", TRACE_FORMAT)
        if fmt != TRACE_FORMAT:
            raise TraceError(f"format {fmt!r} is not a vlmsearch episode trace")
        version = d.get("version", 1)
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise TraceError(f"bad trace version {version!r}")
        if version > TRACE_VERSION:
            raise TraceError(
                f"trace version {version} is newer than this vlmsearch reads "
                f"({TRACE_VERSION}); upgrade vlmsearch"
            )
        preset = d.get("preset")
        world = preset.get("world") if isinstance(preset, dict) else None
        if not isinstance(world, dict) or "width" not in world or "height" not in world:
            raise TraceError("the header has no preset with the grid size")
        for k in ("width", "height"):
            v = world[k]
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= MAX_SIDE:
                raise TraceError(f"preset.world.{k} {v!r:.40} is not an integer in [1, {MAX_SIDE}]")
        task = d.get("task")
        if task is not None and not (
            isinstance(task, dict)
            and isinstance(task.get("vocabulary"), dict)
            and isinstance(task["vocabulary"].get("families"), dict)
            and isinstance(task.get("description"), dict)
            and isinstance(task.get("n_total"), int)
        ):
            raise TraceError("the header's task is malformed")
        params = d.get("planner_params") or {}
        if not isinstance(params, dict):
            raise TraceError("the header's planner_params is not an object")
        strings = {k: _opt_str(d.get(k), k) or "" for k in ("planner", "interface")}
        robots = _int(d.get("robots", 1), "robots")
        team = d.get("team")
        if robots < 1 or (team is not None and not isinstance(team, dict)):
            raise TraceError("the header's robots or team is malformed")
        plan = None if d.get("map") is None else decode_map(d["map"], MAX_SIDE)
        header = cls(
            preset=dict(preset),  # type: ignore[arg-type]
            seed=_int(d.get("seed", 0), "seed"),
            planner=strings["planner"],
            planner_params=dict(params),
            interface=strings["interface"],
            observation_model=_opt_str(d.get("observation_model"), "observation_model") or "",
            task=task,
            scenario=d.get("scenario"),
            result=d.get("result"),
            robots=robots,
            team=team,
            version=version,
            format=fmt,
            occupancy_encoding=_opt_str(d.get("occupancy_encoding"), "occupancy_encoding")
            or OCCUPANCY_ENCODING,
            map=None if plan is None else dict(d["map"]),
        )
        header.__dict__["floor_plan"] = plan  # checked once, here
        return header


@dataclass(frozen=True)
class Trace:
    """A whole episode trace: header and steps 0..T."""

    header: TraceHeader
    steps: tuple[StepRecord, ...]

    def records(self) -> list[dict[str, Any]]:
        """The JSON objects of the file: the header, then one per step."""
        return [
            {"type": "header", **self.header.to_dict()},
            *({"type": "step", **s.to_dict()} for s in self.steps),
        ]

    def write(self, path: Path | str) -> Path:
        """Write the trace as JSON Lines, atomically (temp file + rename)."""
        from vlmsearch.util import atomic_write_text

        out = Path(path)
        text = "".join(json.dumps(rec) + "\n" for rec in self.records())
        atomic_write_text(out, text)
        return out

    @classmethod
    def from_records(cls, records: Iterable[Any], source: str = "<episode>") -> Trace:
        """Validate records (header first, then steps 0..T); `TraceError` names the line."""
        it = iter(records)
        try:
            head = next(it)
        except StopIteration:
            raise TraceError(f"{source}: the trace is empty") from None
        try:
            header = TraceHeader.from_dict(head)
        except TraceError as exc:
            raise TraceError(f"{source}: line 1: {exc}") from None
        steps = []
        for t, rec in enumerate(it):
            try:
                steps.append(StepRecord.from_dict(rec, header.shape, t))
            except TraceError as exc:
                raise TraceError(f"{source}: line {t + 2}: {exc}") from None
            except (KeyError, TypeError, ValueError) as exc:
                raise TraceError(f"{source}: line {t + 2}: malformed step ({exc})") from None
        if not steps:
            raise TraceError(f"{source}: the trace has a header but no steps")
        return cls(header, tuple(steps))


#: The largest trace file read: a 20 x 20 episode of 400 steps writes ~1 MB, one on the
#: largest grid (1024 x 1024) ~3 MB a step; parsing 2 GiB needs ~10 GiB of memory.
MAX_TRACE_BYTES = 2 * 2**30


def read_trace(path: Path | str) -> Trace:
    """Read and validate a trace file; any problem raises one-line `TraceError`."""
    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise TraceError(
            f"{p}: a trace file ends in {', '.join(TRACE_SUFFIXES)} (got {p.suffix or 'none'!r})"
        )
    text = read_user_text(p, "trace file", TraceError, max_bytes=MAX_TRACE_BYTES)
    return Trace.from_records(_parse_lines(text.splitlines(), str(p)), str(p))
