"""The drawable size and outline families: defaults keep today's pixels, values are drawn."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.world.colors import chroma_of, color_rgb
from vlmsearch.world.render import (
    DEFAULT_APPEARANCE,
    OUTLINES,
    SIZES,
    degrade,
    draw_style,
    render,
)

# the module itself (`vlmsearch.world.render` the attribute is the function)
R = importlib.import_module("vlmsearch.world.render")


def _legacy_render(
    attrs: dict[str, str], rng: np.random.Generator, size: int, style: tuple[float, float]
) -> np.ndarray:
    """A frozen copy of `render` before the size and outline families existed."""
    rgb = np.asarray(R.color_rgb(attrs["color"]), dtype=np.float32)
    shape_fn, pattern_fn = R.SHAPES[attrs["shape"]], R.PATTERNS[attrs["pattern"]]
    hue_turn, size_factor = R.DEFAULT_STYLE if style is None else style
    if hue_turn != 0.0:
        rgb = R._turn_hue(rgb, float(hue_turn))
    x, y = R._grid(size)
    scale, dx, dy, rot, phase_u, phase_v = rng.random(6)
    lo, hi = R.SCALE_JITTER
    r = size * R.RADIUS_FRACTION * (lo + (hi - lo) * scale)
    if size_factor != 1.0:
        r *= float(size_factor)
    cx = size / 2.0 + (2.0 * dx - 1.0) * R.OFFSET_FRACTION * size
    cy = size / 2.0 + (2.0 * dy - 1.0) * R.OFFSET_FRACTION * size
    ang = math.radians((2.0 * rot - 1.0) * R.ROTATION_DEG)
    ca, sa = np.float32(math.cos(ang)), np.float32(math.sin(ang))
    xs, ys = x - cx, y - cy
    u = ca * xs + sa * ys
    v = -sa * xs + ca * ys
    alpha = np.clip(0.5 - shape_fn(u, v, r), 0.0, 1.0)[..., None]
    period = size * R.PATTERN_PERIOD_FRACTION
    second = pattern_fn(u + phase_u * period, v + phase_v * period, period)[..., None]
    fill = np.where(second, rgb * R.PATTERN_SHADE, rgb)
    bg = np.asarray(R.BACKGROUND_RGB, dtype=np.float32)
    noise = rng.standard_normal((size, size, 1), dtype=np.float32) * R.BACKGROUND_NOISE
    img = alpha * fill + (1.0 - alpha) * (bg + noise)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def test_values_and_defaults() -> None:
    assert tuple(SIZES) == ("small", "medium", "large")
    assert SIZES["large"] == R.RADIUS_FRACTION
    assert SIZES["small"] < SIZES["medium"] < SIZES["large"]
    assert len(OUTLINES) == 3 and OUTLINES[DEFAULT_APPEARANCE["outline"]] is None
    assert DEFAULT_APPEARANCE["size"] == "large"
    default_rgb = color_rgb(DEFAULT_APPEARANCE["color"])
    assert default_rgb is not None and chroma_of(default_rgb) > 40  # chromatic


def test_value_words_do_not_collide_with_the_default_vocabulary() -> None:
    from vlmsearch.world.attributes import DEFAULT_VOCABULARY

    words = set()
    for fam in ("color", "shape", "pattern"):
        words |= set(DEFAULT_VOCABULARY[fam].values)
    words |= set(R.COLOR_RGB)
    assert not words & (set(SIZES) | set(OUTLINES))


@pytest.mark.parametrize("seed", range(24))
def test_without_the_new_families_renders_are_bit_identical(seed: int) -> None:
    rng = np.random.default_rng(seed)
    attrs = {
        "color": str(rng.choice(list(R.COLOR_RGB))),
        "shape": str(rng.choice(list(R.SHAPES))),
        "pattern": str(rng.choice(list(R.PATTERNS))),
    }
    style = draw_style(float(seed % 2), rng)
    size = (32, 64, 96)[seed % 3]
    for extra in ({}, {"size": "large", "outline": "rimless"}):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        new = render({**attrs, **extra}, a, size=size, style=style)
        old = _legacy_render(attrs, b, size, style)
        np.testing.assert_array_equal(new, old)
        assert a.random() == b.random()  # the same draws


def test_missing_attributes_take_the_default_appearance() -> None:
    a = render({}, np.random.default_rng(3))
    b = render(dict(DEFAULT_APPEARANCE), np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ConfigError):
        render({"size": "huge"}, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        render({"outline": "gold-rimmed"}, np.random.default_rng(0))


def _coverage(img: np.ndarray) -> int:
    diff = np.abs(img.astype(float) - np.asarray(R.BACKGROUND_RGB, float)).max(axis=2)
    return int((diff > 30).sum())


def test_sizes_and_rims_are_drawn() -> None:
    base = {"color": "red", "shape": "circle", "pattern": "solid"}
    areas = [_coverage(render({**base, "size": s}, np.random.default_rng(1))) for s in SIZES]
    assert areas[0] < areas[1] < areas[2]
    plain = render(base, np.random.default_rng(2)).astype(float)
    black = render({**base, "outline": "black-rimmed"}, np.random.default_rng(2)).astype(float)
    white = render({**base, "outline": "white-rimmed"}, np.random.default_rng(2)).astype(float)
    assert (black.sum(axis=2) < 60).sum() > 50  # a dark band
    assert (white.sum(axis=2) > 700).sum() > 50  # a light band
    # the rim lies outside the silhouette: the object's own pixels are untouched
    inside = (plain == [215, 38, 38]).all(axis=2)
    np.testing.assert_array_equal(black[inside], plain[inside])
    np.testing.assert_array_equal(white[inside], plain[inside])
    # and it adds no chroma
    for img in (black, white):
        band = np.abs(img - plain).max(axis=2) > 0
        rimmed = band & (np.ptp(plain, axis=2) <= 1)  # over background only
        assert np.ptp(img[rimmed], axis=1).max() <= 2
    # degrade still works on rimmed views
    assert degrade(black.astype(np.uint8), 0.5, np.random.default_rng(0)).shape == (64, 64, 3)
