"""Re-render the camera images of a trace's VLM queries, deterministically, from its header.

Traces do not store images: an image is a pure function of (episode seed, candidate
cell, that candidate's query index, the viewing distance) (`episode.World.view`), so the
replay rebuilds the world from the header's preset and seed and renders each query again
(at the recorded distance; 0 where a trace has none). Each image is checked against the
digest the trace recorded (`util.image_digest`, 16 digits, version 2) — or, for version-1 traces,
against the recorded blur draw — and left out, with a note, when it does not match (e.g.
the rendering code changed since the trace was written).

A 3D episode (``world.engine=miniworld``) is not re-rendered: its images are crops of the
robot's panoramas, which depend on the path. Its steps carry the camera's crops
(`records.FirstPersonRecord`, PNG), and each query's image is the crop of its object's cell
stored at its step or an earlier one (a view the agent kept and asked about later) whose
digest matches the recorded one. No 3D engine is needed.
"""

from __future__ import annotations

import base64
import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vlmsearch.errors import VlmsearchError
from vlmsearch.replay.trace import Replay

__all__ = [
    "png_data_url",
]


@dataclass
class QueryImages:
    """Images keyed by (step, query number within the step); `note` says what is missing."""

    images: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    n_queries: int = 0
    note: str | None = None

    def get(self, step: int, k: int) -> np.ndarray | None:
        return self.images.get((step, k))


def query_images(replay: Replay) -> QueryImages:
    """Re-render every query image of `replay` (see the module docstring)."""
    from vlmsearch.config import Preset
    from vlmsearch.episode import TRACE_DIGEST_DIGITS
    from vlmsearch.util import image_digest
    from vlmsearch.world.simulator import World

    wanted = [(t, k, q) for t, step in enumerate(replay.steps) for k, q in enumerate(step.queries)]
    out = QueryImages(n_queries=len(wanted))
    if not wanted:
        return out
    if replay.preset.get("world", {}).get("engine", "grid") == "miniworld":
        return _recropped(replay, wanted, out)
    try:
        world = World(Preset.from_dict(replay.preset), replay.header.seed)
    except (VlmsearchError, KeyError, TypeError, ValueError) as exc:
        out.note = f"images not re-rendered: cannot rebuild the world ({exc})"
        return out
    if replay.ground_truth is not None and world.scenario.to_dict() != replay.ground_truth:
        out.note = "images not re-rendered: this vlmsearch generates a different scenario"
        return out
    mismatched = 0
    for t, k, q in wanted:
        try:
            image, blur, _ = world.view(q.cell, q.query_index, q.distance)
        except (KeyError, TypeError, ValueError):
            mismatched += 1
            continue
        digest = q.image_sha256
        ok = digest == image_digest(image, TRACE_DIGEST_DIGITS) if digest else blur == q.blur
        if ok:
            out.images[(t, k)] = image
        else:
            mismatched += 1
    if mismatched:
        out.note = (
            f"{mismatched} of {len(wanted)} query images could not be reproduced "
            "(rendering changed since the trace was written)"
        )
    return out


def _recropped(replay: Replay, wanted: list[tuple[int, int, Any]], out: QueryImages) -> QueryImages:
    """The 3D episode's query images, from the crops its steps stored (module doc)."""
    from vlmsearch.episode import TRACE_DIGEST_DIGITS
    from vlmsearch.records import TraceError, decode_image
    from vlmsearch.util import image_digest

    side = int(replay.preset.get("world", {}).get("image_size", 64))
    missing = 0
    for t, k, q in wanted:
        found = None
        for s in range(t, -1, -1):  # a kept view is asked about after the step that took it
            fp = replay.steps[s].first_person
            for cell, png in () if fp is None else fp.crops:
                if cell != q.cell:
                    continue
                try:
                    image = decode_image(png, (side, side), "a first_person crop")
                except TraceError:
                    continue
                if q.image_sha256 and image_digest(image, TRACE_DIGEST_DIGITS) == q.image_sha256:
                    found = image
                    break
            if found is not None:
                break
        if found is None:
            missing += 1
        else:
            out.images[(t, k)] = found
    if missing:
        out.note = f"{missing} of {len(wanted)} query images are not among the trace's crops"
    return out


def png_data_url(image: np.ndarray) -> str:
    """An RGB uint8 image as a ``data:image/png;base64,…`` URL."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
