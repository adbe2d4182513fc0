"""The embedded VLM reads the size and outline families from pixels alone."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import (
    KNOWN_VALUES,
    family_of,
    percept_of,
)
from vlmsearch.vlm.pixels import segment_object
from vlmsearch.world.colors import COLOR_RGB
from vlmsearch.world.render import OUTLINES, PATTERNS, SHAPES, SIZES, degrade, draw_style, render

perception = importlib.import_module("vlmsearch.vlm.embedded.perception")
CFG = PerceptionConfig()


def _views(family: str, blur: float, n: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """n (true value, degraded view) of random objects with random styles."""
    rng = np.random.default_rng(seed)
    words = tuple(SIZES if family == "size" else OUTLINES)
    out = []
    for i in range(n):
        attrs = {
            "color": str(rng.choice(list(COLOR_RGB))),
            "shape": str(rng.choice(list(SHAPES))),
            "pattern": str(rng.choice(list(PATTERNS))),
            "size": str(rng.choice(list(SIZES))),
            "outline": str(rng.choice(list(OUTLINES))),
        }
        attrs[family] = words[i % len(words)]
        img = degrade(render(attrs, rng, style=draw_style(1.0, rng)), blur, rng)
        out.append((attrs[family], img))
    return out


def _accuracy(family: str, blur: float, n: int = 90, seed: int = 0) -> float:
    hits = 0
    for truth, img in _views(family, blur, n, seed):
        table = percept_of(img, CFG).logits[family]
        hits += max(table, key=table.__getitem__) == truth
    return hits / n


def test_known_values_and_family_of() -> None:
    assert KNOWN_VALUES["size"] == ("small", "medium", "large")
    assert KNOWN_VALUES["outline"] == tuple(OUTLINES)
    assert family_of(["small", "large"]) == "size"
    assert family_of(["black-rimmed", "rimless"]) == "outline"
    assert family_of(["red", "blue"]) == "color"
    assert family_of(["star", "circle"]) == "shape"


@pytest.mark.parametrize("family", ["size", "outline"])
def test_read_correctly_on_sharp_views(family: str) -> None:
    assert _accuracy(family, 0.0) >= 0.95


def test_size_confusion_grows_with_blur() -> None:
    sharp, blurred = _accuracy("size", 0.0, 150), _accuracy("size", 1.0, 150)
    assert blurred < sharp - 0.03


def test_outline_survives_blur_but_not_better_than_sharp() -> None:
    assert 0.85 <= _accuracy("outline", 1.0, 150) <= _accuracy("outline", 0.0, 150)


def test_same_image_same_percept() -> None:
    for _, img in _views("outline", 0.4, 6, 3):
        a, b = percept_of(img, CFG), percept_of(img.copy(), CFG)
        assert a.logits == b.logits


def test_rimless_views_feed_the_old_readers_their_own_coverage() -> None:
    # an image without a rim passes `_without_rim` untouched (the very array), so colour,
    # shape and pattern read exactly what they read before the outline family existed
    rng = np.random.default_rng(11)
    for i in range(60):
        attrs = {
            "color": str(rng.choice(list(COLOR_RGB))),
            "shape": str(rng.choice(list(SHAPES))),
            "pattern": str(rng.choice(list(PATTERNS))),
        }
        if i % 2:
            attrs["size"] = str(rng.choice(list(SIZES)))
        img = degrade(render(attrs, rng, style=draw_style(1.0, rng)), i / 59, rng)
        seg = segment_object(img)
        full = perception.order_quantile(seg.chroma[seg.chroma > perception.CHROMA_MIN], 0.95)
        assert perception._without_rim(seg.alpha, seg.chroma, full) is seg.alpha


def test_old_families_stay_readable_with_a_rim() -> None:
    rng = np.random.default_rng(5)
    hits = 0
    n = 48
    for i in range(n):
        attrs = {
            "color": str(rng.choice(list(COLOR_RGB))),
            "shape": str(rng.choice(list(SHAPES))),
            "pattern": str(rng.choice(list(PATTERNS))),
            "outline": ("black-rimmed", "white-rimmed")[i % 2],
        }
        logits = percept_of(degrade(render(attrs, rng), 0.0, rng), CFG).logits
        hits += all(
            max(logits[f], key=logits[f].__getitem__) == attrs[f]
            for f in ("color", "shape", "pattern")
        )
    assert hits / n >= 0.9
