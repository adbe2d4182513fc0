"""Colour words and their reference sRGB: the built-in ones and those a vocabulary file adds.

The renderer paints a colour value with its reference sRGB and the embedded VLM perceives
colour by comparing an object's hue with every colour word it knows (prior knowledge of
colour words, like a real VLM's; never the scene truth). A user vocabulary file teaches
both new colour words (`register_colors`); the built-in six never change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from vlmsearch.errors import DescriptionError

__all__ = [
    "COLOR_RGB",
    "MIN_CHROMA",
    "MIN_HUE_SEPARATION_DEG",
    "color_hue_deg",
    "color_rgb",
    "extra_colors",
    "known_colors",
    "register_colors",
]

RGB = tuple[int, int, int]

#: Reference sRGB of the built-in colour words.
COLOR_RGB: dict[str, RGB] = {
    "red": (215, 38, 38),
    "blue": (36, 82, 214),
    "green": (34, 160, 64),
    "yellow": (236, 206, 38),
    "purple": (136, 58, 176),
    "orange": (242, 132, 26),
}

#: Colour words added by vocabulary files in this process (name -> sRGB).
_EXTRA: dict[str, RGB] = {}

#: The smallest chroma (distance from the grey axis, grey levels) a colour needs: the
#: embedded VLM finds an object by its chroma against the grey background (`CHROMA_MIN` = 12
#: in `vlm.quality`, with margin for blur and shading), and reads colour by hue.
MIN_CHROMA = 40.0
#: Two colours of one vocabulary need hues at least this far apart (the built-in six are
#: >= 22.5 deg apart): the embedded VLM tells colours by hue alone.
MIN_HUE_SEPARATION_DEG = 15.0


def _chroma(rgb: RGB) -> tuple[float, float]:
    m = sum(rgb) / 3.0
    v = [c - m for c in rgb]
    a = (2.0 * v[0] - v[1] - v[2]) / math.sqrt(6.0)
    b = (v[1] - v[2]) / math.sqrt(2.0)
    return a, b


def color_hue_deg(rgb: RGB) -> float:
    """Hue of an sRGB colour in degrees (the angle of its chroma about the grey axis)."""
    a, b = _chroma(rgb)
    return math.degrees(math.atan2(b, a))


def chroma_of(rgb: RGB) -> float:
    """Distance of an sRGB colour from the grey axis (grey levels)."""
    a, b = _chroma(rgb)
    return math.hypot(a, b)


def color_rgb(name: str) -> RGB | None:
    """The reference sRGB of a colour word (built-in or registered), or None."""
    return COLOR_RGB.get(name, _EXTRA.get(name))


def extra_colors() -> dict[str, RGB]:
    """The colour words vocabulary files added (a copy), in registration order."""
    return dict(_EXTRA)


def known_colors() -> dict[str, RGB]:
    """Every colour word known now: the built-in six, then the registered ones."""
    return {**COLOR_RGB, **_EXTRA}


def register_colors(colors: Mapping[str, RGB]) -> None:
    """Teach the renderer and the embedded VLM new colour words (idempotent).

    A built-in word or an already registered one with another sRGB raises
    `DescriptionError` (one word, one colour, in the whole process).
    """
    for name, rgb in colors.items():
        rgb = (int(rgb[0]), int(rgb[1]), int(rgb[2]))
        known = color_rgb(name)
        if known is not None and known != rgb:
            raise DescriptionError(
                f"colour {name!r} already means sRGB {known}; give {rgb} another name"
            )
    for name, rgb in colors.items():
        if name not in COLOR_RGB:
            _EXTRA[name] = (int(rgb[0]), int(rgb[1]), int(rgb[2]))
