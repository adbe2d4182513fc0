from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.world.attributes import DEFAULT_VOCABULARY
from vlmsearch.world.colors import COLOR_RGB
from vlmsearch.world.render import (
    BACKGROUND_RGB,
    DEFAULT_STYLE,
    HUE_STYLE_FRACTION,
    MIN_HUE_SPACING_DEG,
    SIZE_STYLE,
    blur_sigma,
    degrade,
    draw_style,
    hue_angle,
    render,
)

V = DEFAULT_VOCABULARY


def _attrs(color: str = "red", shape: str = "circle", pattern: str = "solid") -> dict[str, str]:
    return {"color": color, "shape": shape, "pattern": pattern}


def _mask(img: np.ndarray) -> np.ndarray:
    diff = np.abs(img.astype(float) - np.asarray(BACKGROUND_RGB, float)).max(axis=2)
    return diff > 30


def test_render_shape_dtype_size() -> None:
    img = render(_attrs(), np.random.default_rng(0))
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert render(_attrs(), np.random.default_rng(0), size=32).shape == (32, 32, 3)


def test_render_deterministic_and_views_differ() -> None:
    a = render(_attrs(), np.random.default_rng(7))
    b = render(_attrs(), np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(7)
    c, d = render(_attrs(), rng), render(_attrs(), rng)
    assert not np.array_equal(c, d)


def test_colors_distinguishable_by_mean_chroma() -> None:
    rng = np.random.default_rng(1)
    for color in V["color"].values:
        img = render(_attrs(color=color, pattern="solid"), rng).astype(float)
        mean = img[_mask(img.astype(np.uint8))].mean(axis=0)
        dists = {c: np.linalg.norm(mean - np.asarray(rgb)) for c, rgb in COLOR_RGB.items()}
        assert min(dists, key=dists.__getitem__) == color


def test_shapes_distinguishable_by_silhouette_stats() -> None:
    rng = np.random.default_rng(2)
    feats = {}
    for shape in V["shape"].values:
        rows = []
        for _ in range(10):
            m = _mask(render(_attrs(shape=shape), rng))
            ys, xs = np.nonzero(m)
            bbox = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
            rows.append((m.sum() / bbox, (ys.mean() - ys.min()) / (ys.max() - ys.min() + 1)))
        feats[shape] = np.mean(rows, axis=0)
    # Fill ratio of the bounding box separates the shapes' families.
    assert feats["square"][0] > feats["circle"][0] > feats["diamond"][0] > feats["star"][0]
    assert feats["hexagon"][0] > feats["diamond"][0]
    # The triangle's mass sits low (apex up); symmetric shapes sit at the middle.
    assert feats["triangle"][1] > feats["circle"][1] + 0.05


def _texture_energy(img: np.ndarray) -> tuple[float, float, float]:
    g = img.astype(float).mean(axis=2)
    m = _mask(img)
    inner = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    dy = np.abs(g[2:, 1:-1] - g[:-2, 1:-1])[inner].mean()
    dx = np.abs(g[1:-1, 2:] - g[1:-1, :-2])[inner].mean()
    return float(dx), float(dy), float(g[1:-1, 1:-1][inner].std())


def test_patterns_distinguishable_by_texture_stats() -> None:
    rng = np.random.default_rng(3)
    stats = {
        p: np.mean(
            [_texture_energy(render(_attrs(shape="square", pattern=p), rng)) for _ in range(8)], 0
        )
        for p in V["pattern"].values
    }
    assert stats["solid"][2] < 10  # flat fill
    assert all(stats[p][2] > 20 for p in ("striped", "checkerboard", "dotted"))
    # Horizontal stripes vary along y only (up to the small rotation jitter).
    assert stats["striped"][1] > 2 * stats["striped"][0]
    # A checkerboard varies along both axes about equally.
    assert 0.5 < stats["checkerboard"][0] / stats["checkerboard"][1] < 2
    # Dots cover less of the fill than checkerboard squares: lower spread.
    assert stats["dotted"][2] < stats["checkerboard"][2]


def test_blur_sigma_mapping() -> None:
    assert blur_sigma(0.0) == 0.0
    assert blur_sigma(1.0, 64) == pytest.approx(4.0)
    assert blur_sigma(0.5, 128) == pytest.approx(4.0)
    for bad in (-0.1, 1.01, float("nan")):
        with pytest.raises(ConfigError):
            blur_sigma(bad)


def test_degradation_monotone_in_blur() -> None:
    rng = np.random.default_rng(4)
    levels = np.linspace(0, 1, 6)
    energies = np.zeros(len(levels))
    for _ in range(10):
        img = render(_attrs(pattern="checkerboard", shape="square"), rng)
        for i, b in enumerate(levels):
            g = degrade(img, float(b), np.random.default_rng(0)).astype(float).mean(axis=2)
            energies[i] += np.abs(np.diff(g, axis=0)).mean() + np.abs(np.diff(g, axis=1)).mean()
    assert np.all(np.diff(energies) < 0), energies


def test_full_blur_hides_pattern_keeps_color() -> None:
    rng = np.random.default_rng(5)
    a = degrade(render(_attrs(pattern="striped", shape="square"), rng), 1.0, rng)
    b = degrade(render(_attrs(pattern="checkerboard", shape="square"), rng), 1.0, rng)
    sharp = render(_attrs(pattern="striped", shape="square"), rng)

    def centre_std(img: np.ndarray) -> float:
        c = img.shape[0] // 2
        return float(img[c - 8 : c + 8, c - 8 : c + 8].astype(float).mean(axis=2).std())

    # Texture contrast inside the object is mostly gone at full blur.
    assert centre_std(a) < 0.15 * centre_std(sharp)
    assert centre_std(b) < 0.15 * centre_std(sharp)
    mean = a[a.shape[0] // 2 - 6 : a.shape[0] // 2 + 6, a.shape[1] // 2 - 6 : a.shape[1] // 2 + 6]
    mean = mean.reshape(-1, 3).mean(axis=0)
    assert mean[0] > 1.5 * mean[1] and mean[0] > 1.5 * mean[2]  # still clearly red


def test_degrade_rejects_bad_input() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError):
        degrade(np.zeros((8, 8), np.uint8), 0.5, rng)
    with pytest.raises(ConfigError):
        degrade(render(_attrs(), rng), 2.0, rng)
    with pytest.raises(ConfigError):
        # a colour no vocabulary file has taught this process ("teal" may be: garden.toml)
        render({"color": "ultraviolet", "shape": "circle", "pattern": "solid"}, rng)


# -- persistent per-object appearance (styles) -------------------------------------------------

#: SHA-256 of renders + degrades (6 objects x 32/64 px, blur 0.4) by the renderer before
#: styles existed: an unstyled render must stay bit-identical.
UNSTYLED_DIGEST = "36e9176a1f606c8c39005caeb810692556237775226cc3bcfc928c2f1fa27de8"
_OBJECTS = [
    ("red", "circle", "solid"),
    ("blue", "triangle", "striped"),
    ("green", "square", "checkerboard"),
    ("yellow", "star", "dotted"),
    ("orange", "hexagon", "striped"),
    ("purple", "diamond", "solid"),
]


@pytest.mark.parametrize("style", ["absent", None, DEFAULT_STYLE])
def test_unstyled_renders_are_bit_identical_to_before_styles(style: object) -> None:
    import hashlib

    h = hashlib.sha256()
    for i, (c, s, p) in enumerate(_OBJECTS):
        rng = np.random.default_rng(100 + i)
        for size in (32, 64):
            kw = {} if style == "absent" else {"style": style}
            img = render(_attrs(c, s, p), rng, size=size, **kw)  # type: ignore[arg-type]
            h.update(degrade(img, 0.4, rng).tobytes())
    assert h.hexdigest() == UNSTYLED_DIGEST


def _object_hue(img: np.ndarray) -> float:
    px = img[_mask(img)].astype(float)
    return hue_angle(px.mean(axis=0))


def test_style_turns_hue_within_the_colour_class_and_scales_size() -> None:
    assert abs(MIN_HUE_SPACING_DEG - 22.53) < 0.01  # orange vs yellow
    turn = HUE_STYLE_FRACTION * MIN_HUE_SPACING_DEG
    refs = {c: hue_angle(rgb) for c, rgb in COLOR_RGB.items()}
    for color in COLOR_RGB:
        for sign in (-1.0, 1.0):
            img = render(_attrs(color=color), np.random.default_rng(3), style=(sign * turn, 1.0))
            base = render(_attrs(color=color), np.random.default_rng(3))
            shift = (_object_hue(img) - _object_hue(base) + 180) % 360 - 180
            assert shift == pytest.approx(sign * turn, abs=0.5)  # the fill is rounded to uint8
            h = _object_hue(img)
            nearest = min(refs, key=lambda c: abs((h - refs[c] + 180) % 360 - 180))
            assert nearest == color
    small = _mask(render(_attrs(), np.random.default_rng(4), style=(0.0, 0.95))).sum()
    big = _mask(render(_attrs(), np.random.default_rng(4), style=(0.0, 1.05))).sum()
    assert big / small == pytest.approx((1.05 / 0.95) ** 2, rel=0.05)
    with pytest.raises(ConfigError):
        render(_attrs(), np.random.default_rng(0), style=(0.0, 3.0))


def test_draw_style_scales_with_the_jitter_and_draws_nothing_at_zero() -> None:
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    assert draw_style(0.0, rng) == DEFAULT_STYLE and rng.bit_generator.state == state
    styles = np.array([draw_style(1.0, rng) for _ in range(400)])
    bound = HUE_STYLE_FRACTION * MIN_HUE_SPACING_DEG
    assert np.abs(styles[:, 0]).max() <= bound and np.abs(styles[:, 0]).max() > 0.9 * bound
    assert np.abs(styles[:, 1] - 1).max() <= SIZE_STYLE
    half = [draw_style(0.5, np.random.default_rng(k)) for k in range(5)]
    full = [draw_style(1.0, np.random.default_rng(k)) for k in range(5)]
    for (h1, s1), (h2, s2) in zip(half, full, strict=True):  # same draws, half the amount
        assert h1 == pytest.approx(h2 / 2) and s1 - 1 == pytest.approx((s2 - 1) / 2)
    with pytest.raises(ConfigError):
        draw_style(1.5, rng)
