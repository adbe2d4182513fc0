"""Loading floor plans: ``builtin:NAME``, ROS ``map_server`` YAML, images and text maps.

``world.map`` names a map in one of these forms (every mistake raises `MapError`, one line):

- ``builtin:NAME``: a floor plan shipped with the package (``world/maps/NAME.txt``,
  `builtin_maps`);
- ``PATH.yaml`` / ``PATH.yml``: a ROS ``map_server`` map (`read_ros_yaml`, `ros_free`): the
  keys ``image``, ``resolution``, ``origin`` [x, y, yaw], ``occupied_thresh``,
  ``free_thresh``, ``negate`` (all required, as map_server requires them) and ``mode``
  (``trinary``, the default, ``scale`` or ``raw``); ``image`` is relative to the YAML's
  folder. A pixel's occupancy is p = (255 − v)/255 (v/255 with ``negate: 1``), v the mean
  of its colour channels; p > ``occupied_thresh`` is a wall, p < ``free_thresh`` free, and
  everything between — *unknown* space — **counts as a wall**: the robot neither plans
  through nor searches cells the map does not know to be free;
- ``PATH.png`` / ``.pgm`` / ``.jpg`` / ``.jpeg`` / ``.bmp``: a plain image, dark = wall: a
  pixel whose grey value (mean of R, G, B) is below `IMAGE_WALL_BELOW` (darker than 50 %
  grey) or that is mostly transparent is a wall (`image_free`); resolution 1 m per pixel;
- ``PATH.txt`` / ``PATH.map``: a text map, ``#`` wall and ``.`` free, one line per row, the
  first line the top row (y = H − 1); ``;`` starts a comment line, and a comment line
  ``; resolution: 0.25`` gives the metres per cell (`parse_text_map`).

Cell (x, y) follows the ROS convention of `world.floorplan` (x = image column, y = image
row counted from the bottom: image row 0 is y = H − 1). Every loader refuses a map larger
than `MAX_MAP_SIDE` cells a side (an image is measured from its header, before decoding)
and a map with no free cell. Loaded maps are cached per spec and file modification time
(a ROS map: of the YAML and of its image).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import MapError
from vlmsearch.world.floorplan import FloorPlan

__all__ = [
    "IMAGE_SUFFIXES",
    "IMAGE_WALL_BELOW",
    "MAX_MAP_SIDE",
    "ROS_MODES",
    "RosMap",
    "builtin_description",
    "builtin_maps",
    "default_start",
    "free_regions",
    "image_free",
    "load_map",
    "parse_text_map",
    "read_ros_yaml",
    "ros_free",
]

#: Largest map image or text map side, in cells (pixels).
MAX_MAP_SIDE = 4096
#: A plain image's pixel is a wall when its grey value (0..255) is below this: darker than
#: 50 % grey. (Pixels at least 50 % transparent are walls too.)
IMAGE_WALL_BELOW = 128
IMAGE_SUFFIXES = (".png", ".pgm", ".jpg", ".jpeg", ".bmp")
YAML_SUFFIXES = (".yaml", ".yml")
TEXT_SUFFIXES = (".txt", ".map")
#: The keys a ROS map YAML must have (``mode`` is optional, default ``trinary``).
ROS_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh", "negate")
ROS_MODES = ("trinary", "scale", "raw")

_RESOLUTION_LINE = re.compile(r"^;\s*resolution\s*:\s*(.*?)\s*$", re.IGNORECASE)


def builtin_maps() -> tuple[str, ...]:
    """Names of the built-in floor plans (``builtin:NAME``)."""
    folder = resources.files("vlmsearch.world").joinpath("maps")
    names = (p.name.removesuffix(".txt") for p in folder.iterdir() if p.name.endswith(".txt"))
    return tuple(sorted(names))


def builtin_description(name: str) -> str:
    """The one-line description in the header of built-in plan `name` (``; NAME: ...``)."""
    if name not in builtin_maps():
        raise MapError(f"unknown built-in map {name!r}; known: {', '.join(builtin_maps())}")
    text = resources.files("vlmsearch.world").joinpath(f"maps/{name}.txt").read_text()
    for line in text.splitlines():
        if line.startswith(f"; {name}:"):
            return line[len(f"; {name}:") :].strip()
    return ""


def default_start(plan: FloorPlan) -> tuple[int, int]:
    """The start a map world uses by default: the free cell nearest the centre
    (W // 2, H // 2), as `FloorPlan.nearest_free` orders them."""
    w, h = plan.shape
    return plan.nearest_free((w // 2, h // 2))


def free_regions(plan: FloorPlan) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The connected free regions of `plan` under its motion rule.

    Returns (labels, sizes): labels (W, H) gives each free cell its region, numbered by
    size, largest first (ties: the region holding the first free cell in x-major order
    first), and −1 on walls; sizes[k] is the number of free cells of region k.
    """
    from scipy.sparse.csgraph import connected_components

    _, raw = connected_components(plan.move_graph, directed=False)
    raw = raw.reshape(plan.shape)[plan.free]  # x-major order, as free_cells()
    uniq, first, counts = np.unique(raw, return_index=True, return_counts=True)
    order = np.lexsort((first, -counts))  # largest first, then first appearance
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[order] = np.arange(len(uniq))
    labels = np.full(plan.shape, -1, dtype=np.int64)
    labels[plan.free] = rank[np.searchsorted(uniq, raw)]
    return labels, counts[order].astype(np.int64)


def _checked(plan: FloorPlan) -> FloorPlan:
    if plan.n_free == 0:
        raise MapError(f"map {plan.name!r} has no free cell")
    return plan


def _from_rows(rows_free: NDArray[np.bool_], **kwargs: Any) -> FloorPlan:
    """A plan from a (rows, columns) free mask whose row 0 is the top: free[x, y] with y up."""
    return _checked(FloorPlan(rows_free[::-1].T.copy(), **kwargs))


# -- text maps ----------------------------------------------------------------------------------


def parse_text_map(text: str, name: str = "text") -> FloorPlan:
    """A text map: ``#`` wall, ``.`` free, one line per row, first line the top row.

    Lines starting with ``;`` are comments; a comment ``; resolution: R`` sets the metres
    per cell (default 1.0), so a built-in plan reports positions in metres.
    """
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    while lines and not lines[-1].strip():
        lines.pop()
    resolution = 1.0
    for ln in lines:
        m = _RESOLUTION_LINE.match(ln)
        if m is None:
            continue
        try:
            resolution = float(m.group(1))
        except ValueError:
            raise MapError(
                f"text map {name!r}: resolution {m.group(1)!r} is not a number"
            ) from None
        if not (math.isfinite(resolution) and resolution > 0):
            raise MapError(f"text map {name!r}: resolution must be positive, got {m.group(1)}")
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
    return _from_rows(np.array(rows, dtype=bool), resolution=resolution, name=name)


# -- images -------------------------------------------------------------------------------------


def _read_image(path: Path, what: str) -> tuple[NDArray[np.float64], NDArray[np.uint8] | None]:
    """The pixels of the image at `path` as (grey, alpha), both (rows, cols), row 0 the top.

    grey: the mean of the R, G, B channels, 0..255 (16-bit images scaled to 0..255);
    alpha: the alpha channel (0 transparent .. 255 opaque), or None without one. The size
    is checked from the header before the pixels are decoded.
    """
    from PIL import Image

    try:
        with Image.open(path) as img:
            w, h = img.size
            if w > MAX_MAP_SIDE or h > MAX_MAP_SIDE:
                raise MapError(
                    f"{what} {str(path)!r} is {w}x{h} pixels; the largest map is "
                    f"{MAX_MAP_SIDE}x{MAX_MAP_SIDE}"
                )
            mode = img.mode
            if mode.startswith("I"):  # 16/32-bit greyscale (a 16-bit PGM or PNG)
                grey = np.asarray(img, dtype=np.float64) * (255.0 / 65535.0)
                return np.clip(grey, 0.0, 255.0), None
            if mode == "F":
                raise MapError(f"{what} {str(path)!r}: floating-point images are not maps")
            has_alpha = mode in ("RGBA", "RGBa", "LA", "La", "PA") or "transparency" in img.info
            if mode in ("1", "L", "LA", "La") or (mode == "P" and _grey_palette(img)):
                arr = np.asarray(img.convert("LA" if has_alpha else "L"))
                grey = arr[..., 0].astype(np.float64) if has_alpha else arr.astype(np.float64)
            else:
                arr = np.asarray(img.convert("RGBA" if has_alpha else "RGB"))
                grey = arr[..., :3].astype(np.uint16).sum(axis=-1) / 3.0
            alpha = arr[..., -1].astype(np.uint8) if has_alpha else None
            return grey, alpha
    except MapError:
        raise
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as exc:
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise MapError(f"cannot read {what} {str(path)!r}: {detail}") from None


def _grey_palette(img: Any) -> bool:
    palette = img.getpalette() or []
    rgb = np.asarray(palette[: len(palette) // 3 * 3]).reshape(-1, 3)
    return bool(len(rgb) and (rgb == rgb[:, :1]).all())


def image_free(grey: NDArray[np.float64], alpha: NDArray[np.uint8] | None) -> NDArray[np.bool_]:
    """(rows, cols) free mask of a plain image: grey >= `IMAGE_WALL_BELOW` (at least 50 %
    grey) and, with an alpha channel, at least 50 % opaque; every other pixel is a wall."""
    free = np.asarray(grey) >= IMAGE_WALL_BELOW
    if alpha is not None:
        free &= np.asarray(alpha) >= 128
    return free


# -- ROS map_server -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RosMap:
    """The fields of a ROS ``map_server`` YAML (image resolved against the YAML's folder)."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    occupied_thresh: float
    free_thresh: float
    negate: bool
    mode: str = "trinary"


def _number(doc: dict[str, Any], key: str, where: str) -> float:
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise MapError(f"map YAML {where!r}: {key} must be a number, got {v!r}")
    return float(v)


def read_ros_yaml(text: str, where: str = "map.yaml", folder: Path | None = None) -> RosMap:
    """The `RosMap` a map_server YAML document describes; `MapError` (one line) on a
    malformed document, a missing key or a value out of range (thresholds in [0, 1] with
    free_thresh < occupied_thresh, resolution > 0, origin three numbers, negate 0/1)."""
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or type(exc).__name__
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise MapError(f"map YAML {where!r} is malformed{at}: {problem}") from None
    if not isinstance(doc, dict):
        raise MapError(f"map YAML {where!r} is not a mapping of map_server keys")
    missing = [k for k in ROS_KEYS if k not in doc]
    if missing:
        raise MapError(f"map YAML {where!r} lacks {', '.join(missing)}")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"map YAML {where!r}: image must be a file name, got {image!r}")
    resolution = _number(doc, "resolution", where)
    if resolution <= 0:
        raise MapError(f"map YAML {where!r}: resolution must be positive, got {doc['resolution']}")
    origin = doc["origin"]
    if (
        not isinstance(origin, list | tuple)
        or len(origin) != 3
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in origin
        )
    ):
        raise MapError(f"map YAML {where!r}: origin must be [x, y, yaw], got {origin!r}")
    occ = _number(doc, "occupied_thresh", where)
    free = _number(doc, "free_thresh", where)
    if not (0.0 <= free < occ <= 1.0):
        raise MapError(
            f"map YAML {where!r}: thresholds need 0 <= free_thresh < occupied_thresh <= 1, "
            f"got free_thresh {free:g}, occupied_thresh {occ:g}"
        )
    negate = doc["negate"]
    if negate not in (0, 1) or isinstance(negate, float):  # True/False are 1/0
        raise MapError(f"map YAML {where!r}: negate must be 0 or 1, got {negate!r}")
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.strip().lower() not in ROS_MODES:
        raise MapError(
            f"map YAML {where!r}: mode must be one of {', '.join(ROS_MODES)}, got {mode!r}"
        )
    path = Path(image).expanduser()
    if folder is not None and not path.is_absolute():
        path = folder / path
    return RosMap(
        image=str(path),
        resolution=resolution,
        origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        occupied_thresh=occ,
        free_thresh=free,
        negate=bool(negate),
        mode=mode.strip().lower(),
    )


def ros_free(
    grey: NDArray[np.float64], alpha: NDArray[np.uint8] | None, info: RosMap
) -> NDArray[np.bool_]:
    """(rows, cols) free mask of a map_server image, as map_server (ROS 2 ``map_io``) reads it.

    shade s = mean channel / 255 (``trinary`` averages the alpha channel in, as map_server
    does); occupancy p = 1 − s, or s with ``negate``. ``trinary``: p < free_thresh is free,
    p > occupied_thresh occupied, the rest unknown. ``scale``: the same, a not fully opaque
    pixel unknown, and the cells between the thresholds a partial occupancy. ``raw``: the
    grey value is the occupancy in percent (0..100; anything above is unknown), free when
    below free_thresh · 100. Only *free* cells are free here: occupied, partial and unknown
    cells all count as walls.
    """
    g = np.asarray(grey, dtype=np.float64)
    if info.mode == "raw":
        value = np.rint(g)
        return (value <= 100) & (value < info.free_thresh * 100.0)
    if info.mode == "trinary" and alpha is not None:
        g = (3.0 * g + np.asarray(alpha, dtype=np.float64)) / 4.0
    shade = g / 255.0
    p = shade if info.negate else 1.0 - shade
    free = p < info.free_thresh
    if info.mode == "scale" and alpha is not None:
        free &= np.asarray(alpha) == 255
    return free


# -- loading ------------------------------------------------------------------------------------


def _stamp(path: Path, what: str) -> int:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        raise MapError(f"{what} {str(path)!r} does not exist") from None


def load_map(spec: str) -> FloorPlan:
    """The floor plan `spec` names (see the module docstring); cached per spec and file
    modification time."""
    s = str(spec).strip()
    if not s:
        raise MapError("world.map is empty; name a map (builtin:NAME or a file)")
    if s.startswith("builtin:"):
        return _builtin(s[len("builtin:") :])
    path = Path(s).expanduser()
    stamp = _stamp(path, "map file")
    if path.suffix.lower() in YAML_SUFFIXES:
        info = _ros_yaml(str(path), stamp)
        image = Path(info.image)
        return _ros_map(info, str(path), _stamp(image, f"map YAML {s!r}: image"))
    return _load_file(str(path), stamp)


@lru_cache(maxsize=16)
def _builtin(name: str) -> FloorPlan:
    if name not in builtin_maps():
        raise MapError(f"unknown built-in map {name!r}; known: {', '.join(builtin_maps())}")
    text = resources.files("vlmsearch.world").joinpath(f"maps/{name}.txt").read_text()
    return parse_text_map(text, f"builtin:{name}")


@lru_cache(maxsize=16)
def _ros_yaml(path: str, stamp: int) -> RosMap:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        detail = " ".join(str(exc).split())
        raise MapError(f"cannot read map YAML {path!r}: {detail}") from None
    return read_ros_yaml(text, path, Path(path).parent)


@lru_cache(maxsize=16)
def _ros_map(info: RosMap, name: str, image_stamp: int) -> FloorPlan:
    grey, alpha = _read_image(Path(info.image), f"map image of {name!r}")
    return _from_rows(
        ros_free(grey, alpha, info), resolution=info.resolution, origin=info.origin, name=name
    )


@lru_cache(maxsize=16)
def _load_file(path: str, stamp: int) -> FloorPlan:
    suffix = Path(path).suffix.lower()
    if suffix in TEXT_SUFFIXES:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            detail = " ".join(str(exc).split())
            raise MapError(f"cannot read text map {path!r}: {detail}") from None
        return parse_text_map(text, path)
    if suffix in IMAGE_SUFFIXES:
        grey, alpha = _read_image(Path(path), "map image")
        return _from_rows(image_free(grey, alpha), name=path)
    kinds = ", ".join((*YAML_SUFFIXES, *IMAGE_SUFFIXES, *TEXT_SUFFIXES))
    raise MapError(f"map file {path!r}: unknown kind {suffix!r} (use {kinds})")
