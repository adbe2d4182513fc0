"""The embedded VLM's reader of 3D crops: colour under lighting, object kind under perspective.

A 3D crop (`world3d.crops`) is a square first-person view around a detection box: a
MiniWorld object, drawn flat in one colour and lit (its faces darker or lighter, never a
different hue), on the orange-brown wood floor in front of grey stucco walls, sometimes
with another object at the edge. `read_crop` takes the pixels and nothing else.

* Segmentation. MiniWorld's object colours are saturated (HSV saturation 0.8-1 on every
  lit face), the walls are grey (saturation < 0.1) and the floor's wood, measured on
  empty rooms, has hue 29-34 deg and saturation at most 0.60. The coverage of a pixel is
  therefore a ramp of its saturation from `FLOOR_SATURATION` (0.62) to
  `OBJECT_SATURATION` (0.80); pixels darker than value 0.1 (where saturation is noise)
  are left out. The object is the connected component of coverage > 0.5 that is biggest
  near the crop's centre (area x a Gaussian of its centroid's distance to the centre):
  the box is centred on the detection, an intruder sits at the edge.
* Colour. The circular mean of the object's hue weighted by coverage x saturation, as a
  unit vector (cos h, sin h): flat shading scales R, G and B alike, so hue does not move
  with lighting; the floor's hue does not enter because its pixels have no coverage.
* Kind. A silhouette descriptor of the segmented object (`silhouette_features`): the log
  aspect of its bounding box, fill of the box, solidity (area over convex-hull area),
  holes (a key's ring), the vertical position of its centroid, the width profile at 8
  heights and the height profile at 8 columns (each over its maximum), and the shading
  contrast (the spread of value over the mean: a box has flat faces, a ball a gradient).
* Likelihoods. Both families are classified against prototypes learned from a
  *reference split* (`reference`): `world3d.targets.render_crops` with its own seed
  (`REFERENCE_SEED`, no study uses it), every kind x colour at the distances, yaws and
  offsets in the view that the generator stages, rendered once per process and kept in
  memory. Features are standardised by the reference's mean and spread; the distance of a
  crop to a value is the mean squared distance to its `K_NEAREST` nearest reference crops
  of that value, and the distribution is q = (1 - f) softmax(-distance / T) + f / K, with
  one temperature T and one floor f per family fitted on the reference split by
  leave-one-out (each reference crop scored against the others): the (T, f) of a grid that
  minimises the mean negative log-likelihood of the truth. The floor lets a few crops whose
  segmentation took an intruding object cost little without flattening every answer: with
  T alone the fit traded the majority's confidence for them (colour: accuracy 0.97 at a
  mean p(truth) of 0.83 on held-out crops).
  The reference's truth trains the prototypes; at inference only pixels are read.
* Quality. `crop_quality`: the edge width of the coverage map on `vlm.quality`'s scale
  (1 - sigma_edge / (side / 16)), so a far object, upsampled from a few pixels, reads as a
  degraded view, and the failure model of the chat profile (lapses, overconfidence)
  applies to 3D crops exactly as it does to 2D views.

Which reader answers (`reads_as_3d`): a question that names the kind is read here, colour
included; a question about colour alone (interfaces that ask one attribute per request) is
read here when the crop shows the wood floor in its bottom rows (`shows_floor`); any
question with a 2D family goes to the 2D reader without a look at the pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from vlmsearch.numerics import order_quantile
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import Percept, softmax
from vlmsearch.vlm.pixels import sample_rays
from vlmsearch.world.render import BLUR_SIGMA_FRACTION

__all__ = [
    "COLOURS_3D",
    "FLOOR_SATURATION",
    "KINDS_3D",
    "OBJECT_SATURATION",
    "REFERENCE_SEED",
    "CropReading",
    "Reference",
    "asks_about_3d",
    "check_perceivable_3d",
    "coverage",
    "crop_quality",
    "distribution_3d",
    "family_3d",
    "object_mask",
    "percept_3d",
    "read_crop",
    "reads_as_3d",
    "reference",
    "shows_floor",
    "silhouette_features",
]

#: The kinds and colours the reader knows: those the 3D world shows, less grey (the walls).
KINDS_3D: tuple[str, ...] = ("box", "ball", "key", "barrel", "cone", "duckie", "potion")
COLOURS_3D: tuple[str, ...] = ("red", "green", "blue", "purple", "yellow")
#: Saturation ramp of the coverage: at most the floor's (measured max 0.60) is 0, objects'
#: lit faces (0.8-1) are 1.
FLOOR_SATURATION = 0.62
OBJECT_SATURATION = 0.80
_MIN_VALUE = 0.1
#: Seed of the reference split (no study seed: studies spawn from their own root seeds).
REFERENCE_SEED = 2929_3
REFERENCE_SIZE = 560
K_NEAREST = 5
N_PROFILE = 8
_TEMPERATURES = np.geomspace(0.002, 20.0, 81)
#: Floors: the share of probability spread uniformly over the values (a crop whose
#: segmentation took the wrong object lies far from every prototype of its value).
_FLOORS = np.array([0.0, 0.001, 0.003, 0.01, 0.02, 0.05, 0.1, 0.2])
_N_RAYS = 32


def _hsv(image: NDArray[np.uint8]) -> tuple[NDArray[np.float32], ...]:
    """Hue (radians), saturation and value of an RGB image (float32 arrays)."""
    rgb = image.astype(np.float32) / np.float32(255.0)
    mx, mn = rgb.max(axis=2), rgb.min(axis=2)
    sat = (mx - mn) / np.maximum(mx, np.float32(1e-6))
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # the hue angle of the chroma vector (equivalent to HSV hue up to its piecewise warp,
    # but smooth, so a mean over pixels is meaningful)
    hue = np.arctan2(np.float32(math.sqrt(3.0)) * (g - b), 2.0 * r - g - b)
    return hue.astype(np.float32), sat, mx


def coverage(image: NDArray[np.uint8]) -> NDArray[np.float32]:
    """(H, W) in [0, 1]: how much of each pixel is a coloured object (module doc)."""
    _, sat, val = _hsv(image)
    ramp = (sat - FLOOR_SATURATION) / (OBJECT_SATURATION - FLOOR_SATURATION)
    return (np.clip(ramp, 0.0, 1.0) * (val > _MIN_VALUE)).astype(np.float32)


def object_mask(alpha: NDArray[np.float32]) -> NDArray[np.bool_]:
    """The object's pixels: the component of alpha > 0.5 biggest near the centre (all False
    when there is none)."""
    hard = alpha > 0.5
    labels, n = ndimage.label(hard)
    if n == 0:
        return hard
    idx = np.arange(1, n + 1)
    area = ndimage.sum_labels(hard, labels, idx)
    cy, cx = np.asarray(ndimage.center_of_mass(hard, labels, idx), dtype=np.float64).T
    size = alpha.shape[0]
    d2 = ((cy + 0.5 - size / 2) ** 2 + (cx + 0.5 - size / 2) ** 2) / (0.3 * size) ** 2
    best = int(idx[np.argmax(area * np.exp(-0.5 * d2))])
    return np.asarray(labels == best)


def _profile(counts: NDArray[np.float64]) -> NDArray[np.float64]:
    """`counts` resampled at N_PROFILE evenly spaced positions, over its maximum."""
    pos = np.linspace(0.0, counts.size - 1.0, N_PROFILE)
    prof = np.interp(pos, np.arange(counts.size), counts)
    return prof / max(float(counts.max()), 1.0)


def silhouette_features(mask: NDArray[np.bool_], value: NDArray[np.float32]) -> NDArray[np.float64]:
    """The kind descriptor of an object mask (module doc), 6 + 2 * N_PROFILE numbers.

    Written here rather than taken from scikit-image's ``regionprops`` (solidity, Euler
    number): scikit-image is not a dependency, and scipy's labelling and Qhull give the
    same numbers in a few lines.
    """
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    h, w = float(y1 - y0), float(x1 - x0)
    area = float(ys.size)
    box = mask[y0:y1, x0:x1]
    try:  # hull of the pixels' corners, so a one-pixel-wide object has an area
        corners = np.concatenate(
            [np.stack([xs + dx, ys + dy], 1) for dx in (0, 1) for dy in (0, 1)]
        )
        hull = float(ConvexHull(corners).volume)
    except QhullError:
        hull = area
    background, nb = ndimage.label(~box)
    border = np.unique(np.concatenate([background[0], background[-1], background[:, 0],
                                       background[:, -1]]))  # fmt: skip
    holes = float(np.isin(background, np.setdiff1d(np.arange(1, nb + 1), border)).sum())
    v = value[mask].astype(np.float64)
    shading = float(v.std() / max(v.mean(), 1e-6))
    head = [
        math.log(h / w),
        area / (h * w),
        area / max(hull, area),
        holes / area,
        (float(ys.mean()) - y0 + 0.5) / h,
        shading,
    ]
    widths = box.sum(axis=1).astype(np.float64)
    heights = box.sum(axis=0).astype(np.float64)
    return np.concatenate([head, _profile(widths), _profile(heights)])


def _colour_feature(
    image: NDArray[np.uint8], alpha: NDArray[np.float32], mask: NDArray[np.bool_]
) -> NDArray[np.float64]:
    hue, sat, _ = _hsv(image)
    wgt = (alpha * sat * mask).astype(np.float64)
    c, s = float((wgt * np.cos(hue)).sum()), float((wgt * np.sin(hue)).sum())
    n = math.hypot(c, s)
    return np.array([c / n, s / n]) if n > 0 else np.zeros(2)


@dataclass(frozen=True)
class CropFeatures:
    """What the reader measures of one crop (None features: no object found)."""

    colour: NDArray[np.float64] | None
    kind: NDArray[np.float64] | None
    quality: float


def crop_quality(image: NDArray[np.uint8]) -> float:
    """Observation quality of a 3D crop in [0, 1] (module doc); 0 with no coloured object.

    The median, over 32 rays from the coverage's centroid (`vlm.pixels.sample_rays`, the
    2D metric's scan), of the integral of alpha (1 - alpha), times sqrt(pi): the edge blur
    sigma of the coverage, on `vlm.quality.image_quality`'s scale.
    """
    alpha = coverage(image)
    mask = object_mask(alpha)
    if not mask.any():
        return 0.0
    return _quality(alpha * ndimage.binary_dilation(mask, iterations=3))


def _quality(alpha: NDArray[np.float32]) -> float:
    s, step, _, _ = sample_rays(alpha.astype(np.float32), _N_RAYS)
    width = (s * (1.0 - s)).sum(axis=1) * np.float32(step * math.sqrt(math.pi))
    ref = alpha.shape[0] * BLUR_SIGMA_FRACTION
    return float(np.clip(1.0 - order_quantile(width, 0.5) / ref, 0.0, 1.0))


def measure(image: NDArray[np.uint8]) -> CropFeatures:
    """The colour and kind features and the quality of one (square, uint8 RGB) crop."""
    alpha = coverage(image)
    mask = object_mask(alpha)
    if int(mask.sum()) < 4:
        return CropFeatures(None, None, 0.0)
    _, _, value = _hsv(image)
    own = alpha * ndimage.binary_dilation(mask, iterations=3)
    return CropFeatures(
        _colour_feature(image, alpha, mask), silhouette_features(mask, value), _quality(own)
    )


@dataclass(frozen=True)
class _Prototypes:
    """One family's reference: standardised features, their labels and the fitted T."""

    values: tuple[str, ...]
    features: NDArray[np.float64]
    labels: NDArray[np.int64]
    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    temperature: float
    floor: float
    loo_nll: float


def _class_distances(
    x: NDArray[np.float64],
    ref: NDArray[np.float64],
    labels: NDArray[np.int64],
    k: int,
    n_values: int,
    *,
    exclude_self: bool = False,
) -> NDArray[np.float64]:
    """(len(x), n_values): mean of the k smallest squared distances to each value's crops."""
    d2 = ((x[:, None, :] - ref[None, :, :]) ** 2).mean(axis=2)
    if exclude_self:
        np.fill_diagonal(d2, np.inf)
    out = np.empty((x.shape[0], n_values))
    for v in range(n_values):
        dv = d2[:, labels == v]
        kk = min(k, dv.shape[1])
        out[:, v] = np.sort(dv, axis=1)[:, :kk].mean(axis=1) if kk else np.inf
    return out


def _log_softmax(z: NDArray[np.float64]) -> NDArray[np.float64]:
    top = z.max(axis=-1, keepdims=True)
    return z - top - np.log(np.exp(z - top).sum(axis=-1, keepdims=True))


def _fit(
    values: tuple[str, ...], feats: NDArray[np.float64], labels: NDArray[np.int64]
) -> _Prototypes:
    mean = feats.mean(axis=0)
    scale = feats.std(axis=0)
    scale[scale < 1e-9] = 1.0
    z = (feats - mean) / scale
    dist = _class_distances(z, z, labels, K_NEAREST, len(values), exclude_self=True)
    rows = np.arange(labels.size)
    # p(truth) per temperature (T, n), then mixed with each floor: nll (T, floors)
    p_true = np.exp(np.stack([_log_softmax(-dist / t)[rows, labels] for t in _TEMPERATURES]))
    k = len(values)
    mixed = (1.0 - _FLOORS)[None, :, None] * p_true[:, None, :] + (_FLOORS / k)[None, :, None]
    nll = -np.log(np.maximum(mixed, 1e-300)).mean(axis=2)
    ti, fi = np.unravel_index(int(np.argmin(nll)), nll.shape)
    return _Prototypes(
        values, z, labels, mean, scale, float(_TEMPERATURES[ti]), float(_FLOORS[fi]),
        float(nll[ti, fi]),
    )  # fmt: skip


@dataclass(frozen=True)
class Reference:
    """The reader's prototypes for colour and kind (`reference`), with the reference
    split's size and the leave-one-out accuracy and NLL of each family."""

    colour: _Prototypes
    kind: _Prototypes
    size: int

    def log_likelihoods(self, family: str, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """log q of feature vector `x` for each value of `family` ("color" or "kind"):
        q = (1 - floor) softmax(-distance / T) + floor / K (module doc)."""
        p = self.colour if family == "color" else self.kind
        z = (x[None, :] - p.mean) / p.scale
        d = _class_distances(z, p.features, p.labels, K_NEAREST, len(p.values))[0]
        q = np.exp(_log_softmax(-d / p.temperature))
        return np.log((1.0 - p.floor) * q + p.floor / len(p.values))


@lru_cache(maxsize=2)
def reference(seed: int = REFERENCE_SEED, n: int = REFERENCE_SIZE) -> Reference:
    """The prototypes learned from `n` reference crops of `seed` (once per process, ~10 s).

    Raises `Engine3DError` where the 3D engine cannot start: the reader needs it to draw its
    own reference, as the 2D reader draws its shape prototypes from the 2D renderer.
    """
    from vlmsearch.world3d.targets import render_crops

    crops = render_crops(n, KINDS_3D, COLOURS_3D, rng=np.random.default_rng(seed))
    measured = [(measure(c.image), c) for c in crops]
    kept = [(m, c) for m, c in measured if m.kind is not None]
    colour_x = np.array([m.colour for m, _ in kept], dtype=np.float64)
    kind_x = np.array([m.kind for m, _ in kept], dtype=np.float64)
    colour_y = np.array([COLOURS_3D.index(c.colour) for _, c in kept], dtype=np.int64)
    kind_y = np.array([KINDS_3D.index(c.kind) for _, c in kept], dtype=np.int64)
    return Reference(
        _fit(COLOURS_3D, colour_x, colour_y), _fit(KINDS_3D, kind_x, kind_y), len(kept)
    )


@dataclass(frozen=True)
class CropReading:
    """Log-likelihoods per value of colour and kind, and the crop's measured quality;
    `found` is False when no coloured object was segmented (then both are empty)."""

    logits: dict[str, dict[str, float]]
    quality: float
    found: bool
    hue_deg: float = float("nan")


def read_crop(image: NDArray[np.uint8]) -> CropReading:
    """What the 3D reader makes of one crop: the pixels only (module doc). The hue is the
    angle of the object's mean chroma vector about the grey axis, the 2D reader's
    convention (`perception.COLOR_HUE_DEG`)."""
    f = measure(image)
    if f.kind is None or f.colour is None:
        return CropReading({}, 0.0, False)
    ref = reference(REFERENCE_SEED, REFERENCE_SIZE)
    colour = ref.log_likelihoods("color", f.colour)
    kind = ref.log_likelihoods("kind", f.kind)
    return CropReading(
        {
            "color": dict(zip(COLOURS_3D, map(float, colour), strict=True)),
            "kind": dict(zip(KINDS_3D, map(float, kind), strict=True)),
        },
        f.quality,
        True,
        math.degrees(math.atan2(float(f.colour[1]), float(f.colour[0]))),
    )


def family_3d(attribute: AttributeQuery) -> str | None:
    """The 3D family of an attribute: "kind" or "color" by its name, else by its values
    (most of them words of the family), else None."""
    name = attribute.name.strip().lower()
    if name in ("kind", "color"):
        return name
    words = [v.strip().lower() for v in attribute.values]
    for fam, known in (("kind", KINDS_3D), ("color", COLOURS_3D)):
        if 2 * sum(w in known for w in words) > len(words):
            return fam
    return None


def asks_about_3d(attributes: Sequence[AttributeQuery]) -> bool:
    """Whether a question names the object's kind, a family only the 3D world draws."""
    return any(family_3d(a) == "kind" for a in attributes)


#: The wood floor as `shows_floor` finds it: hue, saturation and value ranges around the
#: floor's measured ones (hue 29-34 deg, saturation 0.17-0.60, median 0.56, value
#: 0.53-0.67 on empty rooms), widened for lighting; the crop's bottom rows it looks at, and
#: the share of floor pixels there that makes a first-person crop.
FLOOR_HUE_DEG = (22.0, 40.0)
FLOOR_SAT = (0.3, FLOOR_SATURATION)
FLOOR_VALUE = (0.35, 0.8)
FLOOR_ROWS = 0.15
FLOOR_SHARE = 0.25


def shows_floor(image: NDArray[np.uint8]) -> bool:
    """Whether `image` looks like a first-person crop: its bottom rows show the wood floor.

    Objects stand on the floor and a crop keeps a margin around the box, so the bottom 15 %
    of the rows is mostly floor (at least 0.32 of them in 99 % of 400 rendered crops, median
    1.0); a 2D view's bottom rows are its grey background (at most 0.11 of them floor-like,
    a blurred orange object's halo, over 600 views of each built-in 2D vocabulary at blur
    U[0, 1] and appearance jitter 1). The threshold is `FLOOR_SHARE` (0.25).
    """
    n = max(1, round(image.shape[0] * FLOOR_ROWS))
    hue, sat, val = _hsv(image[-n:])
    h = np.degrees(hue)
    floor = (
        (h > FLOOR_HUE_DEG[0]) & (h < FLOOR_HUE_DEG[1]) & (sat > FLOOR_SAT[0])
        & (sat < FLOOR_SAT[1]) & (val > FLOOR_VALUE[0]) & (val < FLOOR_VALUE[1])
    )  # fmt: skip
    return bool(floor.mean() >= FLOOR_SHARE)


def reads_as_3d(image: NDArray[np.uint8], attributes: Sequence[AttributeQuery]) -> bool:
    """Whether the embedded VLM reads this question about this image with the 3D reader.

    The request carries no flag (the model reads only the image and the words, as a server
    would). A question that names the kind (`asks_about_3d`) is a 3D one, colour included; a
    question about colour only is one when the image shows the floor (`shows_floor`):
    interfaces that ask one attribute per request ask colour alone. Every other question
    (any 2D family in it) goes to the 2D reader without looking, so 2D answers are as
    before.
    """
    if asks_about_3d(attributes):
        return True
    if not attributes or any(family_3d(a) != "color" for a in attributes):
        return False
    return shows_floor(image)


def check_perceivable_3d(attributes: Sequence[AttributeQuery]) -> str | None:
    """The one-line reason the 3D reader cannot answer `attributes`, or None if it can."""
    for a in attributes:
        fam = family_3d(a)
        if fam is None:
            return (
                f"the embedded VLM cannot perceive attribute {a.name!r} in a 3D crop; it reads "
                "color and kind from first-person crops. Drop the family from the vocabulary "
                "or ask a real VLM (--backend openai)"
            )
        known = KINDS_3D if fam == "kind" else COLOURS_3D
        bad = [v for v in a.values if v.strip().lower() not in known]
        if bad:
            return (
                f"the embedded VLM cannot perceive {fam} {bad[0]!r} in a 3D crop; it knows "
                f"{', '.join(known)}"
            )
    return None


def percept_3d(image: NDArray[np.uint8]) -> Percept:
    """`read_crop` as the embedded VLM's `Percept`: logits of color and kind; evidence the
    crop's quality and the object's hue in degrees (`persistent.fingerprint` reads both)."""
    r = read_crop(image)
    if not r.found:
        return Percept({}, {"reason": "no coloured object", "quality": 0.0}, found=False)
    return Percept(r.logits, {"quality": r.quality, "hue_deg": r.hue_deg, "reader": "3d"})


def distribution_3d(
    percept: Percept, attribute: AttributeQuery, cfg: PerceptionConfig
) -> NDArray[np.float64]:
    """q over `attribute.values` from a 3D percept (uniform when nothing was seen); a value
    the reader does not know gets the lowest log-likelihood less `cfg.unknown_value_penalty`,
    as in the 2D reader (`check_perceivable` refuses such values before any request)."""
    k = len(attribute.values)
    fam = family_3d(attribute)
    if not percept.found or fam is None or fam not in percept.logits:
        return np.full(k, 1.0 / k)
    table = percept.logits[fam]
    logits = np.array([table.get(v.strip().lower(), np.nan) for v in attribute.values])
    known = ~np.isnan(logits)
    if not known.any():
        return np.full(k, 1.0 / k)
    logits[~known] = logits[known].min() - cfg.unknown_value_penalty
    return softmax(logits)
