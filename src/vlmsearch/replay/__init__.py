"""Replays of one episode: load a trace, write a self-contained HTML viewer or an animation.

`load_trace` / `replay_from_result` give a validated `Replay`; `write_html` writes the
interactive page (no network needed), `write_animation` a GIF (or MP4 with PyAV).
"""

from __future__ import annotations

from vlmsearch.replay.animate import ANIMATION_SUFFIXES, frame_steps, write_animation
from vlmsearch.replay.html import HTML_SUFFIXES, render_html, write_html
from vlmsearch.replay.images import QueryImages, query_images
from vlmsearch.replay.trace import (
    Replay,
    ReplayError,
    load_trace,
    replay_from_records,
    replay_from_result,
)

__all__ = [
    "ANIMATION_SUFFIXES",
    "HTML_SUFFIXES",
    "QueryImages",
    "Replay",
    "ReplayError",
    "frame_steps",
    "load_trace",
    "query_images",
    "render_html",
    "replay_from_records",
    "replay_from_result",
    "write_animation",
    "write_html",
]
