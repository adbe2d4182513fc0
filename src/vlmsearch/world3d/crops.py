"""Crops of a panorama around detection boxes, sized for the VLM.

A crop reads pixels and a box only — never which entity (if any) the box came from — so
what the VLM sees of a false alarm and of a real object is made the same way.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from vlmsearch.errors import ConfigError
from vlmsearch.world3d.camera import Box2D, Panorama

__all__ = ["crop", "crop_square", "detection_crop"]

CROP_SIZE_RANGE = (8, 1024)


def crop_square(box: Box2D, width: int, height: int, margin: float) -> tuple[int, int, int, int]:
    """The square pixel window (x0, y0, x1, y1) for `box` in a `width` × `height` frame.

    Its side is the box's longer side × (1 + 2·`margin`), at most the frame's shorter side;
    it is centred on the box and shifted, not cut, where it would leave the frame, so the
    crop is never padded with pixels that were not rendered."""
    x0, y0, x1, y1 = box
    side = max(x1 - x0, y1 - y0) * (1 + 2 * margin)
    side_px = max(1, min(math.ceil(side), width, height))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    left = min(max(round(cx - side_px / 2), 0), width - side_px)
    top = min(max(round(cy - side_px / 2), 0), height - side_px)
    return (left, top, left + side_px, top + side_px)


def crop(
    frame: NDArray[np.uint8], box: Box2D, size: int = 64, margin: float = 0.25
) -> NDArray[np.uint8]:
    """(size, size, 3) uint8: the square window of `crop_square` around `box` in the (H, W, 3)
    `frame`, resized with Pillow (bilinear; area averaging when shrinking, via ``reducing_gap``)."""
    if not (isinstance(size, int) and CROP_SIZE_RANGE[0] <= size <= CROP_SIZE_RANGE[1]):
        lo, hi = CROP_SIZE_RANGE
        raise ConfigError(f"crop size must be an integer from {lo} to {hi} px, got {size!r}")
    if not (math.isfinite(margin) and 0 <= margin <= 2):
        raise ConfigError(f"crop margin must be between 0 and 2, got {margin!r}")
    h, w = frame.shape[:2]
    x0, y0, x1, y1 = crop_square(box, w, h, margin)
    img = Image.fromarray(np.ascontiguousarray(frame[y0:y1, x0:x1]))
    out = img.resize((size, size), Image.Resampling.BILINEAR, reducing_gap=2.0)
    return np.asarray(out, dtype=np.uint8)


def detection_crop(
    panorama: Panorama, view: int, box: Box2D, size: int = 64, margin: float = 0.25
) -> NDArray[np.uint8]:
    """`crop` of view `view` of `panorama` (pass a `Detection`'s ``view`` and ``box``)."""
    return crop(panorama.rgb[view], box, size, margin)
