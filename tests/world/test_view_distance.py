"""The camera's blur grows with the viewing distance: min(1, b + s·d) on top of today's draw."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.config import apply_overrides, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.world.render import degrade, render
from vlmsearch.world.simulator import World

PAPER = get_preset("wide-view")
SLOPED = PAPER.with_overrides(blur={"distance_slope": 0.35})


def test_slope_zero_views_do_not_depend_on_the_distance() -> None:
    world = World(PAPER, 5)
    for cand in world.scenario.candidates[:4]:
        for index in range(3):
            image, blur, seed = world.view(cand.cell, index)
            for d in (1, 2, 3):
                img_d, blur_d, seed_d = world.view(cand.cell, index, d)
                assert blur_d == blur and seed_d == seed and np.array_equal(img_d, image)


def test_distance_zero_is_todays_view_whatever_the_slope() -> None:
    base, sloped = World(PAPER, 5), World(SLOPED, 5)
    for cand in base.scenario.candidates[:4]:
        image, blur, seed = base.view(cand.cell, 1)
        img_s, blur_s, seed_s = sloped.view(cand.cell, 1, 0)
        assert blur_s == blur and seed_s == seed and np.array_equal(img_s, image)


def test_a_farther_view_is_blurrier_by_the_slope() -> None:
    """Same view index: blur(d) = min(1, blur(0) + s·d), the image degraded at that level."""
    world = World(SLOPED, 5)
    s = SLOPED.blur.distance_slope
    clipped = 0
    for cand in world.scenario.candidates:
        for index in range(3):
            _, b0, seed0 = world.view(cand.cell, index)
            for d in (1, 2, 3):
                img, blur, seed = world.view(cand.cell, index, d)
                assert blur == min(1.0, b0 + s * d)
                assert blur > b0 or b0 == 1.0
                assert seed == seed0  # the VLM stream does not depend on the distance
                clipped += blur == 1.0
    assert clipped > 0  # some views saturate at blur 1
    # the image is today's render, degraded at the distance blur (same camera stream order)
    cand = world.scenario.candidates[0]
    img, blur, _ = world.view(cand.cell, 0, 1)
    rng = np.random.default_rng(world._stream(2, cand.cell, 0))
    rng.uniform(SLOPED.blur.low, SLOPED.blur.high)
    raw = render(cand.attribute_dict(), rng, size=SLOPED.world.image_size, style=cand.style)
    assert np.array_equal(img, degrade(raw, blur, rng))


def test_camera_counts_views_and_passes_the_distance() -> None:
    a, b = World(SLOPED, 3), World(SLOPED, 3)
    cell = a.scenario.candidates[0].cell
    img, blur, seed, index = a.camera(cell, 1)
    img_v, blur_v, seed_v = b.view(cell, 0, 1)
    assert index == 0 and blur == blur_v and seed == seed_v and np.array_equal(img, img_v)
    assert a.camera(cell)[3] == 1


def test_bad_distances_and_slopes_are_refused() -> None:
    world = World(SLOPED, 3)
    cell = world.scenario.candidates[0].cell
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="distance"):
            world.view(cell, 0, bad)  # type: ignore[arg-type]
    assert apply_overrides(PAPER, ["blur.distance_slope=0.6"]).blur.distance_slope == 0.6
    for bad in ("-0.2", "nan", "inf"):
        with pytest.raises(ConfigError):
            apply_overrides(PAPER, [f"blur.distance_slope={bad}"])
