"""The embedded VLM's perception: pixels -> `Percept` (log-likelihoods) -> q per attribute.

Colour from the chroma's hue, shape from the silhouette's radial profile against prototypes
the model draws itself, pattern from texture band energies (the package docstring says how).
Nothing here knows the scenario: the only input is the image.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import ndimage

from vlmsearch.numerics import fdot, order_quantile, scalar_atan2
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.pixels import CHROMA_MIN, sample_rays, segment_object
from vlmsearch.world.colors import COLOR_RGB, extra_colors
from vlmsearch.world.render import (
    BLUR_SIGMA_FRACTION,
    OUTLINES,
    PATTERN_PERIOD_FRACTION,
    PATTERN_SHADE,
    PATTERNS,
    RADIUS_FRACTION,
    RIM_WIDTH_FRACTION,
    SCALE_JITTER,
    SHAPES,
    SIZES,
)

__all__ = [
    "COLOR_HUE_DEG",
    "N_SHAPE_RAYS",
    "family_of",
    "known_words",
    "percept_of",
    "prepare_prototypes",
    "softmax",
    "tempered",
]

#: Families of value words the model can perceive, and the words it knows.
KNOWN_VALUES: dict[str, tuple[str, ...]] = {
    "color": tuple(COLOR_RGB),
    "shape": tuple(SHAPES),
    "pattern": tuple(PATTERNS),
    "size": tuple(SIZES),
    "outline": tuple(OUTLINES),
}
_B1 = np.array([2.0, -1.0, -1.0]) / math.sqrt(6.0)
_B2 = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
N_SHAPE_RAYS = 48
_PATTERN_BLURS = np.arange(0.0, 5.01, 0.5)  # template edge blurs, px at 64 px
#: Rim pixels (`_without_rim`): coverage below this is a white rim (the coverage noise of
#: a rimless view is ~0.035, so it is never that low); coverage above _BLACK_RIM_ALPHA with
#: chroma below _BLACK_RIM_CHROMA of the object's full chroma is a black rim (a rimless
#: pixel that covered has chroma >= 0.45 * PATTERN_SHADE of it, the darkest tone).
_WHITE_RIM_ALPHA = -0.25
_BLACK_RIM_ALPHA = 0.5
_BLACK_RIM_CHROMA = 0.1
#: Size: the model's allowance (a fraction either way) for objects of one size word
#: differing in size, on top of the drawing's scale jitter: its own prior, not the world's
#: per-object style (which it is never told).
_SIZE_SLACK = 0.05
#: The log-radius range of one size word, relative to its nominal radius.
_SIZE_JITTER_LOG = (
    math.log(SCALE_JITTER[0] * (1.0 - _SIZE_SLACK)),
    math.log(SCALE_JITTER[1] * (1.0 + _SIZE_SLACK)),
)


def _hue_direction(v: np.ndarray) -> np.ndarray:
    x = np.array([float(fdot(v, _B1)), float(fdot(v, _B2))])
    n = float(np.hypot(x[0], x[1]))
    return x / n if n > 0 else x


_COLOR_DIRS = np.array(
    [_hue_direction(np.asarray(c, float) - np.mean(c)) for c in COLOR_RGB.values()]
)


def _hue_deg(v: np.ndarray) -> float:
    """The angle (degrees) of a chroma vector about the grey axis, in the (_B1, _B2) plane."""
    return math.degrees(math.atan2(float(fdot(v, _B2)), float(fdot(v, _B1))))


#: The hue (degrees) of every colour word's reference sRGB, as the model measures hue.
COLOR_HUE_DEG: dict[str, float] = {
    name: _hue_deg(np.asarray(c, float) - np.mean(c)) for name, c in COLOR_RGB.items()
}


def known_words(family: str) -> tuple[str, ...]:
    """The words the model knows for a family (colours: the built-in ones, then any taught)."""
    if family == "color":
        return (*KNOWN_VALUES["color"], *extra_colors())
    return KNOWN_VALUES[family]


@lru_cache(maxsize=8)
def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    c = np.arange(size, dtype=np.float32) + np.float32(0.5 - size / 2.0)
    x, y = np.meshgrid(c, c, indexing="xy")
    return x, y


def _radial_profile(alpha: np.ndarray) -> np.ndarray:
    """r(theta) on N_SHAPE_RAYS rays, divided by its RMS (scale-free)."""
    s, step, _, _ = sample_rays(alpha, N_SHAPE_RAYS)
    r = s.sum(axis=1) * np.float32(step)
    return r / np.float32(max(float(np.sqrt(np.mean(r * r))), 1e-6))


def _edge_width(alpha: np.ndarray) -> float:
    s, step, _, _ = sample_rays(alpha, 32)
    return order_quantile((s * (1.0 - s)).sum(axis=1) * np.float32(step * math.sqrt(math.pi)), 0.5)


@lru_cache(maxsize=16)
def _shape_prototypes(
    size: int, rotations: tuple[float, ...], blurs: tuple[float, ...]
) -> np.ndarray:
    """Radial profiles (n_shapes, n_templates, rays) of every SHAPES entry, drawn by the model."""
    x, y = _grid(size)
    r = size * RADIUS_FRACTION * float(np.mean(SCALE_JITTER))
    out = np.empty((len(SHAPES), len(rotations) * len(blurs), N_SHAPE_RAYS), dtype=np.float32)
    for i, fn in enumerate(SHAPES.values()):
        j = 0
        for rot in np.deg2rad(rotations):
            ca, sa = np.float32(math.cos(rot)), np.float32(math.sin(rot))
            alpha = np.clip(0.5 - fn(ca * x + sa * y, -sa * x + ca * y, r), 0.0, 1.0)
            alpha = alpha.astype(np.float32)
            for b in blurs:
                a = (
                    ndimage.gaussian_filter(alpha, b * size / 64.0, mode="nearest", truncate=3.0)
                    if b > 0
                    else alpha
                )
                out[i, j] = _radial_profile(a)
                j += 1
    out.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def _bands(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean rfft2 masks of the x, y and diagonal bands, their bin counts, and the noise band."""
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    rad = np.hypot(fx, fy)
    ang = np.degrees(scalar_atan2(np.abs(fy), fx))  # SIMD-independent (`numerics`)
    f0 = 1.0 / (size * PATTERN_PERIOD_FRACTION)
    ring = (rad >= 0.72 * f0) & (rad <= 1.28 * f0)
    bx = ring & (ang <= 22.5)
    by = ring & (ang >= 67.5)
    bd = (rad >= 1.12 * f0) & (rad <= 1.76 * f0) & (ang > 22.5) & (ang < 67.5)
    masks = np.stack([bx, by, bd])
    noise = rad >= min(2.0 * f0, 0.3)
    return masks, masks.sum(axis=(1, 2)).astype(np.float64), noise


def _band_energy(tex: np.ndarray, w: np.ndarray, size: int) -> tuple[np.ndarray, float, float]:
    """Band energies of the windowed texture, noise energy per bin (median-based), sum of w^2."""
    masks, _, noise = _bands(size)
    sw = float(w.sum())
    mu = float((w * tex).sum()) / sw
    spec = np.fft.rfft2(w * (tex - np.float32(mu)))
    power = spec.real * spec.real + spec.imag * spec.imag
    energy = np.array([float(power[m].sum()) for m in masks])
    floor = order_quantile(power[noise], 0.5) / math.log(2.0)
    return energy, floor, float((w * w).sum())


@lru_cache(maxsize=16)
def _pattern_templates(size: int) -> tuple[tuple[str, ...], np.ndarray]:
    """Band energy per unit window energy, (patterns, blurs, 3), of unit-brightness textures."""
    x, y = _grid(size)
    period = size * PATTERN_PERIOD_FRACTION
    w = np.clip((0.28 * size - np.hypot(x, y)) / 2.0, 0.0, 1.0).astype(np.float32)
    names = tuple(n for n in PATTERNS if n != "solid")
    out = np.zeros((len(names), len(_PATTERN_BLURS), 3))
    rng = np.random.default_rng(0)  # pattern phases of the model's own drawings
    for i, name in enumerate(names):
        for rot in np.deg2rad((-8.0, 0.0, 8.0)):
            for _ in range(2):
                ca, sa = np.float32(math.cos(rot)), np.float32(math.sin(rot))
                u = ca * x + sa * y + np.float32(rng.random() * period)
                v = -sa * x + ca * y + np.float32(rng.random() * period)
                tex = np.where(PATTERNS[name](u, v, period), PATTERN_SHADE, 1.0).astype(np.float32)
                for k, b in enumerate(_PATTERN_BLURS):
                    t = (
                        ndimage.gaussian_filter(tex, b * size / 64.0, mode="nearest", truncate=3.0)
                        if b > 0
                        else tex
                    )
                    e, _, sw2 = _band_energy(t, w, size)
                    out[i, k] += e / sw2
        out[i] /= 6.0
    out.setflags(write=False)
    return names, out


def _without_rim(alpha: np.ndarray, chroma: np.ndarray, full_chroma: float) -> np.ndarray:
    """The coverage map with the strongest rim pixels set to 0 (`alpha` itself if none).

    An achromatic rim shows only in the grey channel of the segmentation: a black one as
    coverage without chroma, a white one as negative coverage. Those pixels would widen
    the silhouette, break the edge-width reading and ring in the texture; a rimless view
    has none (the thresholds sit many noise sds away), so its readings are unchanged.
    """
    rim = (alpha < np.float32(_WHITE_RIM_ALPHA)) | (
        (alpha > np.float32(_BLACK_RIM_ALPHA))
        & (chroma < np.float32(_BLACK_RIM_CHROMA * full_chroma))
    )
    if not rim.any():
        return alpha
    # the pixels a black rim shares with the object's anti-aliased edge read as fully
    # covered and dark: one pixel more of the covered rim goes too
    black = rim & (alpha > np.float32(_BLACK_RIM_ALPHA))
    if black.any():
        rim |= ndimage.binary_dilation(black) & (alpha > np.float32(_BLACK_RIM_ALPHA))
    return np.where(rim, np.float32(0.0), alpha)


@lru_cache(maxsize=1)
def _shape_areas() -> tuple[np.ndarray, np.ndarray]:
    """(area / r^2, rim band area / area) of every SHAPES entry, drawn by the model.

    Drawn once on a 256-px canvas at radius 80 px with the renderer's shape functions and
    rim width: the model's prior knowledge of how much of the view each shape fills.
    """
    n, radius = 256, 80.0
    c = np.arange(n, dtype=np.float32) + np.float32(0.5 - n / 2.0)
    x, y = np.meshgrid(c, c, indexing="xy")
    area, rim = np.empty(len(SHAPES)), np.empty(len(SHAPES))
    for i, fn in enumerate(SHAPES.values()):
        sd = fn(x, y, radius)
        inside = float(np.clip(0.5 - sd, 0.0, 1.0).sum(dtype=np.float64))
        grown = float(np.clip(0.5 - sd + np.float32(RIM_WIDTH_FRACTION * radius), 0.0, 1.0).sum())
        area[i] = inside / radius**2
        rim[i] = (grown - inside) / inside
    area.setflags(write=False)
    rim.setflags(write=False)
    return area, rim


def _frame(a: np.ndarray) -> np.ndarray:
    """The 2-px border of a square image (where `segment_object` reads the background)."""
    return np.concatenate(
        [a[:2].ravel(), a[-2:].ravel(), a[2:-2, :2].ravel(), a[2:-2, -2:].ravel()]
    )


def _log_uniform_blur(x: float, lo: float, hi: float, sd: float) -> float:
    """log density at x of Uniform[lo, hi] convolved with N(0, sd^2) (scalar `math`)."""
    k = 1.0 / (sd * math.sqrt(2.0))
    p = 0.5 * (math.erf((x - lo) * k) - math.erf((x - hi) * k)) / (hi - lo)
    return math.log(max(p, 1e-300))


def _log_normal_pdf(x: float, mu: float, sd: float) -> float:
    return -0.5 * ((x - mu) / sd) ** 2 - math.log(sd)


def _log_mix(log_w: Sequence[float], ll: Sequence[float]) -> float:
    """log sum_i exp(log_w_i + ll_i), with scalar `math` (the same on every CPU)."""
    terms = [a + b for a, b in zip(log_w, ll, strict=True)]
    top = max(terms)
    return top + math.log(sum(math.exp(t - top) for t in terms))


def _size_and_outline(
    seg_alpha: np.ndarray,
    alpha: np.ndarray,
    chroma: np.ndarray,
    full_chroma: float,
    background: float,
    shape_logits: np.ndarray,
    width: float,
    cfg: PerceptionConfig,
) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Size and outline log-likelihoods, and their evidence, from blur-invariant areas.

    Blur moves coverage and chroma about but keeps their sums, so both readings rest on
    totals over the view (less the background's, read on the frame). The object's own
    area is its total chroma over the chroma of its fully covered interior (the mean over
    the eroded core: patterned objects included); the rim adds grey coverage without
    chroma, so the grey total less that area is the rim's signed area. Size: each shape's
    radius from the area (`_shape_areas`), against each size word's jitter range in log
    radius, mixed over the shape posterior. Outline: the rim's area over the object's,
    against what each shape's rim would add (black +1, white 1 - 255 / background grey,
    rimless 0 times it), mixed over the shape posterior likewise.
    """
    side = alpha.shape[0]
    n = alpha.size
    fg = chroma > np.float32(CHROMA_MIN)
    core = ndimage.binary_erosion((alpha > 0.95) & fg, iterations=2)
    if np.count_nonzero(core) < 16:
        core = (alpha > 0.95) & fg
    m_core = float(chroma[core].mean(dtype=np.float64)) if np.count_nonzero(core) >= 16 else 0.0
    m_core = m_core if m_core > CHROMA_MIN else full_chroma
    m_bg = order_quantile(_frame(chroma), 0.5)
    a_bg = order_quantile(_frame(seg_alpha), 0.5)
    area = max((float(chroma.sum(dtype=np.float64)) - n * m_bg) / m_core, 1.0)
    rim_area = float(seg_alpha.sum(dtype=np.float64)) - n * a_bg - area
    k_area, k_rim = _shape_areas()
    top = float(shape_logits.max())
    log_w = [float(v) - top for v in shape_logits]  # the shape posterior, unnormalized
    widen = math.sqrt(1.0 + (width / cfg.shape_edge_scale) ** 2)
    size_sd = cfg.size_sigma * widen
    radius = [0.5 * math.log(area / (float(k) * side * side)) for k in k_area]
    size_ll = {
        name: _log_mix(
            log_w,
            [
                _log_uniform_blur(
                    r,
                    math.log(frac) + _SIZE_JITTER_LOG[0],
                    math.log(frac) + _SIZE_JITTER_LOG[1],
                    size_sd,
                )
                for r in radius
            ],
        )
        for name, frac in SIZES.items()
    }
    excess = rim_area / area
    out_sd = cfg.outline_sigma * widen
    outline_ll = {}
    for name, grey in OUTLINES.items():
        gain = 0.0 if grey is None else 1.0 - grey / max(background, 1.0)
        ll = [_log_normal_pdf(excess / float(k), gain, out_sd) for k in k_rim]
        outline_ll[name] = _log_mix(log_w, ll)
    evidence = {"object_area_px": area, "rim_excess": excess}
    return size_ll, outline_ll, evidence


def prepare_prototypes(size: int, cfg: PerceptionConfig) -> None:
    """Draw (and cache, shared by all instances) the shape and texture prototypes for `size`."""
    _shape_prototypes(size, cfg.shape_rotations, cfg.shape_blurs)
    _pattern_templates(size)


@dataclass(frozen=True)
class Percept:
    """Log-likelihoods the model read from one image, per family over the words it knows.

    `logits[family][value]`; `evidence` holds diagnostics (edge width in px at 64 px, the
    image quality the model measures from it, texture band excess in noise units, ...).
    `found` is False when no object was seen (quality 0).
    """

    logits: Mapping[str, Mapping[str, float]]
    evidence: Mapping[str, Any] = field(default_factory=dict)
    found: bool = True


def percept_of(image: np.ndarray, cfg: PerceptionConfig) -> Percept:
    """Everything the model reads from one (contiguous, checked) RGB image."""
    img = image
    h, w = img.shape[:2]
    if h != w:  # centre square crop: the model looks at the middle of the view
        s = min(h, w)
        img = img[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    size = img.shape[0]
    if size < 16:
        return Percept({}, {"reason": "image smaller than 16 px", "quality": 0.0}, found=False)
    seg = segment_object(img)
    if not seg.found:
        return Percept({}, {"reason": "no coloured object", "quality": 0.0}, found=False)
    full_chroma = order_quantile(seg.chroma[seg.chroma > CHROMA_MIN], 0.95)
    alpha = _without_rim(seg.alpha, seg.chroma, full_chroma)
    unit = 64.0 / size
    width = _edge_width(alpha) * unit
    blur = math.sqrt(max(width * width - cfg.sharp_edge_width**2, 0.0))
    # the image quality the model reads from its own edge measurement (image_quality's scale)
    quality = min(max(1.0 - width / (64.0 * BLUR_SIGMA_FRACTION), 0.0), 1.0)

    # colour: hue direction of the summed chroma vector
    fg_chroma = float(seg.chroma[seg.chroma > CHROMA_MIN].sum())
    # fixed-order sums (no BLAS: `numerics`), so the answer is the same on every CPU
    agreement = min(math.hypot(*map(float, seg.hue)) / max(fg_chroma, 1e-9), 1.0)
    colour = cfg.color_kappa * agreement * fdot(_COLOR_DIRS, _hue_direction(seg.hue))
    colour_table = dict(zip(COLOR_RGB, map(float, colour), strict=True))
    taught = extra_colors()  # colour words a vocabulary file taught the model
    if taught:
        dirs = np.array(
            [_hue_direction(np.asarray(c, float) - np.mean(c)) for c in taught.values()]
        )
        more = cfg.color_kappa * agreement * fdot(dirs, _hue_direction(seg.hue))
        colour_table.update(zip(taught, map(float, more), strict=True))

    # shape: radial profile against the model's own prototypes
    protos = _shape_prototypes(size, cfg.shape_rotations, cfg.shape_blurs)
    prof = _radial_profile(alpha)
    d2 = ((protos - prof) ** 2).mean(axis=2).min(axis=1)
    sigma = cfg.shape_sigma * math.sqrt(1.0 + (width / cfg.shape_edge_scale) ** 2)
    shape = -d2 / (2.0 * sigma * sigma)

    # pattern: texture band energies against each pattern's prediction
    rgb = img.astype(np.float32)
    luma = rgb[..., 0] * _LUMA[0] + rgb[..., 1] * _LUMA[1] + rgb[..., 2] * _LUMA[2]
    tex = (luma - (1.0 - alpha) * np.float32(seg.background)) / np.maximum(alpha, 0.5)
    win = np.clip((alpha - 0.7) / 0.3, 0.0, 1.0)
    inside = win > 0.5
    pattern_names, templates = _pattern_templates(size)
    evidence: dict[str, Any] = {
        "edge_width_px64": width,
        "quality": quality,
        "shape_distance": np.sqrt(d2),
        # the object's measured hue, read by the fingerprint (`persistent.fingerprint`)
        "hue_deg": _hue_deg(seg.hue.astype(np.float64)),
    }
    if np.count_nonzero(inside) < 16:
        pattern = np.zeros(len(PATTERNS))  # no interior to read texture from
    else:
        energy, floor, sw2 = _band_energy(tex, win, size)
        _, nbins, _ = _bands(size)
        total_floor = floor + cfg.pattern_internal_noise**2 * sw2
        excess = (energy - nbins * floor) / total_floor
        noise_var = total_floor / sw2
        kf = min(blur / 0.5, len(_PATTERN_BLURS) - 1.001)
        k0 = int(kf)
        fr = kf - k0
        log_e = (1.0 - fr) * np.log(templates[:, k0] + 1e-30) + fr * np.log(
            templates[:, k0 + 1] + 1e-30
        )
        e = np.exp(log_e)  # predicted band energy per unit brightness^2, (H, 3)
        bright = order_quantile(tex[inside], 0.95)
        mu = bright * bright * e.sum(axis=1) / noise_var  # predicted total excess
        frac = e / e.sum(axis=1, keepdims=True)
        z = np.linspace(-3.0, 3.0, 25)
        log_prior = -0.5 * z * z
        log_prior -= np.log(np.exp(log_prior).sum())
        c = mu[:, None, None] * np.exp(cfg.pattern_contrast_sd * z)[None, :, None]
        pred = c * frac[:, None, :]
        var = nbins + 2.0 * pred + (cfg.pattern_template_error * pred) ** 2
        ll = -0.5 * (((excess - pred) ** 2) / var + np.log(var / nbins)).sum(axis=-1)
        ll = ll + log_prior
        top = ll.max(axis=1, keepdims=True)
        patterned = top[:, 0] + np.log(np.exp(ll - top).sum(axis=1))
        solid = -0.5 * float((excess**2 / nbins).sum())
        by_name = {"solid": solid, **dict(zip(pattern_names, patterned, strict=True))}
        pattern = np.array([by_name[n] for n in PATTERNS])
        evidence.update(
            texture_excess=excess, texture_predicted=dict(zip(pattern_names, mu, strict=True))
        )
    size_ll, outline_ll, area_evidence = _size_and_outline(
        seg.alpha, alpha, seg.chroma, full_chroma, seg.background, shape, width, cfg
    )
    evidence.update(area_evidence)
    return Percept(
        {
            "color": colour_table,
            "shape": dict(zip(SHAPES, map(float, shape), strict=True)),
            "pattern": dict(zip(PATTERNS, map(float, pattern), strict=True)),
            "size": size_ll,
            "outline": outline_ll,
        },
        evidence,
    )


def family_of(values: Sequence[str]) -> str | None:
    """Which family of words the values belong to (most of them known), else None."""
    best, hits = None, 0
    for fam in KNOWN_VALUES:
        words = known_words(fam)
        n = sum(v.strip().lower() in words for v in values)
        if n > hits:
            best, hits = fam, n
    return best


def softmax(x: np.ndarray) -> np.ndarray:
    """exp(x) normalized (shifted by max x for range)."""
    z = np.exp(x - x.max())
    return z / z.sum()


def distribution_from_percept(
    percept: Percept, attribute: AttributeQuery, cfg: PerceptionConfig
) -> np.ndarray:
    """The categorical q over `attribute.values` (uniform when the model cannot perceive it)."""
    k = len(attribute.values)
    fam = family_of(attribute.values)
    if not percept.found or fam is None or fam not in percept.logits:
        return np.full(k, 1.0 / k)
    table = percept.logits[fam]
    logits = np.array([table.get(v.strip().lower(), np.nan) for v in attribute.values])
    known = ~np.isnan(logits)
    logits[~known] = logits[known].min() - cfg.unknown_value_penalty
    return softmax(logits)


def tempered(q: np.ndarray, temperature: float) -> np.ndarray:
    """softmax(log q / T): q sharpened (T < 1) or flattened (T > 1)."""
    return softmax(np.log(np.maximum(q, 1e-300)) / temperature)
