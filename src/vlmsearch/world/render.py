"""Synthetic candidate images and camera-like degradation.

`render` draws one object (shape filled with colour and pattern) on a neutral,
slightly noisy background with seeded jitter of scale, position, rotation and
pattern phase, so no two views are pixel-identical. Shapes are signed-distance
predicates on a coordinate grid (the Minigrid idiom: fill predicates into
arrays, cache the grids), which keeps a 64x64 render well under a millisecond.

`degrade` applies a Gaussian blur whose sigma grows linearly with the blur
level: sigma = blur * image_size / 16 pixels (4 px at 64x64), then mild sensor
noise. At blur 1.0 the pattern's fundamental (period image_size/8) is damped by
exp(-2 pi^2 sigma^2 f^2) ~ 0.7 %, so stripes and checkerboard become nearly
indistinguishable while colour (the DC component) stays intact.

Per-object appearance (`WorldConfig.appearance_jitter`): real objects of one kind differ
slightly, so an object may carry a persistent *style* (hue turn, size factor), drawn once
per object by `draw_style` and passed to every `render` of it. The hue turn is at most
`HUE_STYLE_FRACTION` of the smallest spacing between two colour words' reference hues
(`MIN_HUE_SPACING_DEG`, 22.5 deg between orange and yellow), so the colour class never
changes; the default style (0, 1) renders exactly as an object without one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from functools import lru_cache

import numpy as np
from scipy import ndimage

from vlmsearch.errors import ConfigError
from vlmsearch.numerics import fdot, scalar_atan2
from vlmsearch.world.colors import COLOR_RGB, color_rgb

__all__ = [
    "BACKGROUND_RGB",
    "DEFAULT_APPEARANCE",
    "DEFAULT_STYLE",
    "HUE_STYLE_FRACTION",
    "MIN_HUE_SPACING_DEG",
    "OUTLINES",
    "PATTERNS",
    "RIM_WIDTH_FRACTION",
    "SHAPES",
    "SIZES",
    "SIZE_STYLE",
    "Style",
    "draw_style",
    "hue_angle",
]

#: Neutral grey background (sRGB) before noise.
BACKGROUND_RGB = (128, 128, 128)
#: Background noise standard deviation (grey levels).
BACKGROUND_NOISE = 4.0
#: Sensor noise added by `degrade` after blurring (grey levels).
SENSOR_NOISE = 2.0
#: Second tone of patterned fills: the colour darkened to this fraction.
PATTERN_SHADE = 0.35
#: Nominal object radius as a fraction of the image side, and its jitter range.
RADIUS_FRACTION = 0.36
SCALE_JITTER = (0.85, 1.0)
#: Max centre offset (fraction of side) and rotation (degrees) of the jitter.
OFFSET_FRACTION = 0.05
ROTATION_DEG = 10.0
#: Size value -> nominal radius as a fraction of the image side. "large" is RADIUS_FRACTION,
#: so an image without a size attribute is drawn as before sizes existed. The steps (x0.78,
#: about 0.25 in log radius) exceed the log-width of SCALE_JITTER (ln(1/0.85) = 0.16) with
#: room for the measurement, and about equal it with the style's size factor on top
#: (ln(1.05/0.95 / 0.85) = 0.26): with appearance jitter at most the extreme corners of two
#: neighbours touch. A smaller "small" would starve the texture reading (a small object's
#: radius is 11-15 px at 64 px, under two pattern periods).
SIZES: dict[str, float] = {"small": 0.22, "medium": 0.28, "large": RADIUS_FRACTION}
#: Outline value -> the grey level of a rim drawn just outside the silhouette (None: no rim).
#: The rim is achromatic, so it adds no chroma: colour and the chroma-based silhouette stay
#: the object's own, and the rim shows only in the grey (coverage) channel of
#: `vlm.pixels.segment_object`: black reads as extra coverage, white as negative coverage.
OUTLINES: dict[str, float | None] = {"black-rimmed": 0.0, "white-rimmed": 255.0, "rimless": None}
#: Rim width as a fraction of the object's radius (2.3 px on a large object at 64 px): the
#: rimmed silhouette is the same shape at every size.
RIM_WIDTH_FRACTION = 0.1
#: The appearance of an attribute the object does not have (a vocabulary without that
#: family): the drawing before sizes and rims existed; a chromatic colour, because the
#: segmentation finds the object by its chroma.
DEFAULT_APPEARANCE: dict[str, str] = {
    "color": "blue",
    "shape": "circle",
    "pattern": "solid",
    "size": "large",
    "outline": "rimless",
}
#: Pattern period as a fraction of the side (8 px at 64x64).
PATTERN_PERIOD_FRACTION = 1.0 / 8.0
#: sigma_max = image_size * BLUR_SIGMA_FRACTION at blur level 1.0.
BLUR_SIGMA_FRACTION = 1.0 / 16.0

#: An object's persistent appearance: (hue turn in degrees about the grey axis, size factor).
Style = tuple[float, float]
#: The style of an object without per-object variation (renders as before styles existed).
DEFAULT_STYLE: Style = (0.0, 1.0)
#: At appearance_jitter 1 the hue turn is uniform in +/- this fraction of
#: `MIN_HUE_SPACING_DEG` (+/- 5.6 deg): a quarter of the way to the nearest other colour
#: word at most, so the nearest reference hue (the colour class) never changes.
HUE_STYLE_FRACTION = 0.25
#: At appearance_jitter 1 the size factor is uniform in 1 +/- this (on top of SCALE_JITTER).
SIZE_STYLE = 0.05

_HUE_B1 = np.array([2.0, -1.0, -1.0]) / np.sqrt(6.0)
_HUE_B2 = np.array([0.0, 1.0, -1.0]) / np.sqrt(2.0)


def hue_angle(rgb: tuple[float, float, float] | np.ndarray) -> float:
    """Hue of an sRGB colour in degrees: the angle of its chroma about the grey axis."""
    v = np.asarray(rgb, dtype=np.float64)
    v = v - v.mean()
    return math.degrees(math.atan2(float(fdot(v, _HUE_B2)), float(fdot(v, _HUE_B1))))


def _min_hue_spacing() -> float:
    hues = [hue_angle(c) for c in COLOR_RGB.values()]
    return min(
        abs((a - b + 180.0) % 360.0 - 180.0) for i, a in enumerate(hues) for b in hues[i + 1 :]
    )


#: The smallest angle between two colour words' reference hues (`COLOR_RGB`), in degrees.
MIN_HUE_SPACING_DEG = _min_hue_spacing()


def draw_style(jitter: float, rng: np.random.Generator) -> Style:
    """A persistent per-object style at appearance jitter `jitter` in [0, 1].

    Hue turn uniform in +/- jitter * HUE_STYLE_FRACTION * MIN_HUE_SPACING_DEG, size factor
    uniform in 1 +/- jitter * SIZE_STYLE (two draws from `rng`); jitter 0 gives
    `DEFAULT_STYLE` without drawing.
    """
    if not 0.0 <= jitter <= 1.0:
        raise ConfigError(f"appearance jitter must be in [0, 1], got {jitter}")
    if jitter == 0.0:
        return DEFAULT_STYLE
    u_hue, u_size = rng.uniform(-1.0, 1.0, size=2)
    hue = jitter * HUE_STYLE_FRACTION * MIN_HUE_SPACING_DEG * float(u_hue)
    return (float(hue), float(1.0 + jitter * SIZE_STYLE * float(u_size)))


def _turn_hue(rgb: np.ndarray, degrees: float) -> np.ndarray:
    """`rgb` with its chroma turned by `degrees` about the grey axis (brightness kept)."""
    v = rgb.astype(np.float64)
    mean = v.mean()
    a, b = fdot(v - mean, _HUE_B1), fdot(v - mean, _HUE_B2)
    t = math.radians(degrees)  # scalar C-library trigonometry: the same on every CPU
    a2, b2 = a * math.cos(t) - b * math.sin(t), a * math.sin(t) + b * math.cos(t)
    return np.clip(mean + a2 * _HUE_B1 + b2 * _HUE_B2, 0.0, 255.0).astype(np.float32)


@lru_cache(maxsize=8)
def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (x right, y down), cached per size."""
    c = np.arange(size, dtype=np.float32) + 0.5
    x, y = np.meshgrid(c, c, indexing="xy")
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def _regular_polygon_sd(u: np.ndarray, v: np.ndarray, r: float, n: int, phase: float) -> np.ndarray:
    """Signed distance (approximate, exact near edges) to a regular n-gon of circumradius r."""
    # scalar C-library trigonometry (float64, as before): the same on every CPU (`numerics`)
    apothem = r * np.float64(math.cos(math.pi / n))
    angles = phase + 2.0 * np.pi * (np.arange(n) + 0.5) / n
    sd = np.full(u.shape, -np.inf, dtype=np.float32)
    for a in angles:  # n <= 6 half-planes: a tiny fixed loop, vectorized over pixels
        ca, sa = np.float64(math.cos(a)), np.float64(math.sin(a))
        np.maximum(sd, u * ca + v * sa - apothem, out=sd)
    return sd


def _circle(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    return np.sqrt(u * u + v * v) - r


def _square(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    return np.maximum(np.abs(u), np.abs(v)) - 0.8 * r


def _diamond(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    return (np.abs(u) + np.abs(v) - r) / np.sqrt(2.0)


def _triangle(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    # Apex up (y grows downwards): edge normals at 90 deg (bottom) and +/-30 deg up.
    return _regular_polygon_sd(u, v + 0.15 * r, 1.1 * r, 3, np.pi / 2 - np.pi / 3)


def _hexagon(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    return _regular_polygon_sd(u, v, r, 6, 0.0)


def _star(u: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    # Five-pointed star in polar form: radius alternates linearly between r and 0.45 r.
    rho = np.sqrt(u * u + v * v)
    theta = scalar_atan2(u, -v)  # 0 at the top
    t = np.abs(((theta * 5.0 / (2.0 * np.pi)) % 1.0) - 0.5) * 2.0  # 1 at points, 0 between
    return rho - (0.45 * r + 0.55 * r * t)


#: Shape name -> signed-distance function sd(u, v, r) (negative inside).
SHAPES: dict[str, Callable[[np.ndarray, np.ndarray, float], np.ndarray]] = {
    "triangle": _triangle,
    "circle": _circle,
    "square": _square,
    "diamond": _diamond,
    "hexagon": _hexagon,
    "star": _star,
}


def _solid(u: np.ndarray, v: np.ndarray, period: float) -> np.ndarray:
    return np.zeros(u.shape, dtype=bool)


def _striped(u: np.ndarray, v: np.ndarray, period: float) -> np.ndarray:
    return np.floor(v / (period / 2.0)).astype(np.int32) % 2 == 1


def _checkerboard(u: np.ndarray, v: np.ndarray, period: float) -> np.ndarray:
    h = period / 2.0
    return (np.floor(u / h).astype(np.int32) + np.floor(v / h).astype(np.int32)) % 2 == 1


def _dotted(u: np.ndarray, v: np.ndarray, period: float) -> np.ndarray:
    du = (u % period) - period / 2.0
    dv = (v % period) - period / 2.0
    return du * du + dv * dv <= (0.28 * period) ** 2


#: Pattern name -> predicate of the *second tone* in shape-local coordinates.
PATTERNS: dict[str, Callable[[np.ndarray, np.ndarray, float], np.ndarray]] = {
    "solid": _solid,
    "striped": _striped,
    "checkerboard": _checkerboard,
    "dotted": _dotted,
}


def render(
    attributes: Mapping[str, str],
    rng: np.random.Generator,
    *,
    size: int = 64,
    style: Style | None = None,
) -> np.ndarray:
    """Render one candidate as an RGB uint8 image of shape (size, size, 3).

    `attributes` may hold `color`, `shape`, `pattern`, `size` (`SIZES`) and `outline`
    (`OUTLINES`); a missing one takes `DEFAULT_APPEARANCE` (other keys are ignored), so an
    object without size and outline is drawn, draw for draw and pixel for pixel, as before
    those families existed. Jitter: scale in SCALE_JITTER x SIZES[size], centre offset up
    to OFFSET_FRACTION of the side, rotation up to +/-ROTATION_DEG, random pattern phase,
    background noise of BACKGROUND_NOISE grey levels. A rim is a band RIM_WIDTH_FRACTION of
    the radius wide just outside the silhouette, painted in the outline's grey. `style` is
    the object's persistent appearance (`draw_style`): its colour turned by style[0]
    degrees of hue and its size scaled by style[1]; None or `DEFAULT_STYLE` leaves both as
    they are (and the pixels identical to an unstyled render). Neither the style, the size
    nor the outline draws anything from `rng`.
    """

    def value(family: str) -> str:
        return attributes.get(family, DEFAULT_APPEARANCE[family])

    try:
        known = color_rgb(value("color"))
        if known is None:
            raise KeyError(value("color"))
        rgb = np.asarray(known, dtype=np.float32)
        shape_fn = SHAPES[value("shape")]
        pattern_fn = PATTERNS[value("pattern")]
        radius_fraction = SIZES[value("size")]
        rim = OUTLINES[value("outline")]
    except KeyError as exc:
        raise ConfigError(f"cannot render attribute value {exc.args[0]!r}") from None
    if not 16 <= size <= 512:
        raise ConfigError("image size must be in [16, 512]")
    hue_turn, size_factor = DEFAULT_STYLE if style is None else style
    if not (np.isfinite(hue_turn) and 0.5 <= size_factor <= 1.2):
        raise ConfigError(f"bad object style {style!r}: want (hue degrees, size in [0.5, 1.2])")
    if hue_turn != 0.0:
        rgb = _turn_hue(rgb, float(hue_turn))
    x, y = _grid(size)
    scale, dx, dy, rot, phase_u, phase_v = rng.random(6)
    r = size * radius_fraction * (SCALE_JITTER[0] + (SCALE_JITTER[1] - SCALE_JITTER[0]) * scale)
    if size_factor != 1.0:
        r *= float(size_factor)
    cx = size / 2.0 + (2.0 * dx - 1.0) * OFFSET_FRACTION * size
    cy = size / 2.0 + (2.0 * dy - 1.0) * OFFSET_FRACTION * size
    ang = math.radians((2.0 * rot - 1.0) * ROTATION_DEG)
    ca, sa = np.float32(math.cos(ang)), np.float32(math.sin(ang))
    xs, ys = x - cx, y - cy
    u = ca * xs + sa * ys
    v = -sa * xs + ca * ys
    sd = shape_fn(u, v, r)
    alpha = np.clip(0.5 - sd, 0.0, 1.0)[..., None]
    period = size * PATTERN_PERIOD_FRACTION
    second = pattern_fn(u + phase_u * period, v + phase_v * period, period)[..., None]
    fill = np.where(second, rgb * PATTERN_SHADE, rgb)
    bg = np.asarray(BACKGROUND_RGB, dtype=np.float32)
    noise = rng.standard_normal((size, size, 1), dtype=np.float32) * BACKGROUND_NOISE
    if rim is None:  # today's expression, bit for bit
        img = alpha * fill + (1.0 - alpha) * (bg + noise)
    else:
        # rim coverage: the silhouette grown by the rim width, less the object's own
        grown = np.clip(0.5 - sd + np.float32(RIM_WIDTH_FRACTION * r), 0.0, 1.0)[..., None]
        band = grown - alpha
        img = alpha * fill + band * np.float32(rim) + (1.0 - grown) * (bg + noise)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def blur_sigma(blur: float, size: int = 64) -> float:
    """Gaussian sigma in pixels for a blur level in [0, 1]: blur * size / 16."""
    if not (0.0 <= blur <= 1.0) or not np.isfinite(blur):
        raise ConfigError(f"blur must be in [0, 1], got {blur}")
    return float(blur) * size * BLUR_SIGMA_FRACTION


def degrade(image: np.ndarray, blur: float, rng: np.random.Generator) -> np.ndarray:
    """Blur an RGB uint8 image at level `blur` in [0, 1] and add mild sensor noise.

    sigma = `blur_sigma(blur, side)`; blur 0 only adds the sensor noise.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ConfigError("degrade expects an RGB uint8 image of shape (H, W, 3)")
    sigma = blur_sigma(blur, image.shape[0])
    img = image.astype(np.float32)
    if sigma > 0:
        img = ndimage.gaussian_filter(img, sigma=(sigma, sigma, 0), mode="nearest", truncate=3.0)
    img += rng.standard_normal((*img.shape[:2], 1), dtype=np.float32) * SENSOR_NOISE
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
