"""The pixel front end shared by the embedded VLM and the image-quality metric: the one
coloured object segmented from the grey background (`segment_object`) and rays across it.

How the segmentation works. The background is a neutral grey and camera noise is
achromatic, so a pixel is p = alpha * s * c + (1 - alpha) * g * (1, 1, 1): coverage
alpha, a pattern shade s scaling the object's colour c, background grey g. The
chroma vector (p minus its grey component) is alpha * s * c_perp, so its direction
is the object's hue whatever alpha and s are, and its length m = alpha * s * |c_perp|.
With rho = (c . e) / |c_perp| (e the unit grey axis; estimated from the most
saturated pixels) the coverage is recovered exactly, pattern and all:
alpha = 1 - (p . e - rho * m) / (g * sqrt 3). Blur is linear, so this still holds
on blurred images, where alpha is the blurred silhouette.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.numerics import fdot, order_quantile, table_cos_sin

__all__ = [
    "CHROMA_MIN",
    "ObjectSegmentation",
    "check_image",
    "sample_rays",
]

#: Pixels with chroma magnitude (grey levels) below this are treated as background.
#: Background and camera noise are achromatic, so background chroma is only
#: rounding noise (< 2); the darkest pattern shade of the least saturated colour
#: still has chroma > 25.
CHROMA_MIN = 12.0
#: Fewer foreground pixels than this fraction of the image means "no object seen".
MIN_OBJECT_FRACTION = 0.01
#: Radial step (pixels at 64 px, scaled with the image) of `sample_rays`.
RAY_STEP_64 = 0.5
_SQRT3 = float(np.sqrt(3.0))


@dataclass(frozen=True)
class ObjectSegmentation:
    """What the pixel front end found in one RGB image.

    `alpha` is the estimated coverage (float32, not clipped: noise makes it stray
    slightly outside [0, 1]); `chroma` the chroma magnitude m; `hue` the summed
    chroma vector (its direction is the object's hue, length its total chroma);
    `background` the grey level g; `rho` the object's grey-to-chroma ratio;
    `found` is False when the image holds no coloured object (then `alpha` is 0).
    """

    alpha: np.ndarray
    chroma: np.ndarray
    hue: np.ndarray
    background: float
    rho: float
    found: bool


def check_image(image: np.ndarray) -> None:
    """Raise `ConfigError` unless `image` is an RGB uint8 array (H, W, 3) of at least 8 px."""
    if (
        not isinstance(image, np.ndarray)
        or image.ndim != 3
        or image.shape[2] != 3
        or image.dtype != np.uint8
    ):
        raise ConfigError("expected an RGB uint8 image of shape (H, W, 3)")
    if min(image.shape[:2]) < 8:
        raise ConfigError(f"image too small: {image.shape[1]}x{image.shape[0]} pixels")


def segment_object(image: np.ndarray) -> ObjectSegmentation:
    """Separate the single coloured object from the grey background (see module docstring)."""
    check_image(image)
    planes = np.ascontiguousarray(image.transpose(2, 0, 1), dtype=np.float32)
    r, gr, b = planes  # planar channels: fast arithmetic
    total = r + gr + b  # = sqrt(3) * (p . e)
    m = np.sqrt(np.maximum(r * r + gr * gr + b * b - total * total / np.float32(3.0), 0.0))
    frame = np.concatenate(
        [total[:2].ravel(), total[-2:].ravel(), total[2:-2, :2].ravel(), total[2:-2, -2:].ravel()]
    )
    g = order_quantile(frame, 0.5) / 3.0
    fg = m > CHROMA_MIN
    n_fg = int(np.count_nonzero(fg))
    if n_fg < MIN_OBJECT_FRACTION * m.size or g <= 1.0:
        zeros = np.zeros(m.shape, dtype=np.float32)
        return ObjectSegmentation(zeros, m, np.zeros(3, np.float32), g, 0.0, False)
    # per-channel sums over fg, in a fixed order (no BLAS: `numerics`)
    sums = np.where(fg, planes, np.float32(0.0)).reshape(3, -1).sum(axis=1)
    hue = (sums - sums.sum() / np.float32(3.0)).astype(np.float32)
    mf = m[fg]
    lum = total / np.float32(_SQRT3)
    # rho from the most saturated pixels: those in the top half of the chroma range
    # are (nearly) fully covered, so their grey/chroma ratio is the object's own.
    strong = fg & (m >= 0.5 * order_quantile(mf, 0.95))
    rho = order_quantile(lum[strong] / m[strong], 0.25)
    denom = np.float32(g * _SQRT3)
    alpha = 1.0 - (lum - np.float32(rho) * m) / denom
    core = (alpha > 0.95) & fg
    if np.count_nonzero(core) >= 16:  # refine rho on the fully covered interior
        rho = order_quantile(lum[core] / m[core], 0.5)
        alpha = 1.0 - (lum - np.float32(rho) * m) / denom
    return ObjectSegmentation(alpha, m, hue, g, rho, True)


@lru_cache(maxsize=16)
def _rays(size: int, n_rays: int) -> tuple[np.ndarray, np.ndarray, float]:
    step = RAY_STEP_64 * size / 64.0
    rho = np.arange(step / 2.0, size / 2.0, step, dtype=np.float32)
    th = np.arange(n_rays, dtype=np.float32) * np.float32(2.0 * np.pi / n_rays)
    cos, sin = table_cos_sin(th)  # the C library's, not a SIMD level's (`numerics`)
    dx = cos.astype(np.float32)[:, None] * rho[None, :]
    dy = sin.astype(np.float32)[:, None] * rho[None, :]
    dx.setflags(write=False)
    dy.setflags(write=False)
    return dx, dy, step


def sample_rays(alpha: np.ndarray, n_rays: int) -> tuple[np.ndarray, float, float, float]:
    """Bilinear samples of `alpha` along `n_rays` rays from its centroid.

    Returns (samples of shape (n_rays, n_steps), radial step, centroid x, centroid y);
    ray k points at angle 2 pi k / n_rays (x right, y down).
    """
    h, w = alpha.shape
    wts = np.clip(alpha, 0.0, 1.0)
    tot = float(wts.sum())
    cx = float(fdot(wts.sum(axis=0), np.arange(w, dtype=np.float32) + 0.5)) / tot
    cy = float(fdot(wts.sum(axis=1), np.arange(h, dtype=np.float32) + 0.5)) / tot
    dx, dy, step = _rays(min(h, w), n_rays)
    u = np.clip(dx + np.float32(cx - 0.5), 0.0, np.float32(w - 1.001))
    v = np.clip(dy + np.float32(cy - 0.5), 0.0, np.float32(h - 1.001))
    i0 = u.astype(np.intp)
    j0 = v.astype(np.intp)
    fu = u - i0.astype(np.float32)
    fv = v - j0.astype(np.float32)
    flat = alpha.ravel()
    idx = j0 * w + i0
    a00 = flat.take(idx)
    a01 = flat.take(idx + 1)
    a10 = flat.take(idx + w)
    a11 = flat.take(idx + w + 1)
    top = a00 + (a01 - a00) * fu
    bot = a10 + (a11 - a10) * fu
    return top + (bot - top) * fv, step, cx, cy
