"""The embedded VLM's 3D crop reader (`vlm.embedded.perception3d`): colour and kind from
first-person crops, from the pixels only, well above chance at short range."""

from __future__ import annotations

import inspect
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.vlm.base import AttributeQuery, CapabilityError
from vlmsearch.vlm.embedded import perception3d as p3
from vlmsearch.vlm.embedded.model import EmbeddedVLM, check_perceivable
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world3d.targets import CropSetConfig, CropView, render_crops

pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.fixture(scope="module")
def near_crops(engine: ModuleType) -> list[CropView]:
    """70 crops within 3 m, from a seed no study or the reference split uses."""
    rng = np.random.default_rng(11)
    return render_crops(70, p3.KINDS_3D, p3.COLOURS_3D, rng=rng, config=CropSetConfig(max_range=3))


def _top(table: dict[str, float]) -> str:
    return max(table, key=lambda v: table[v])


def test_reads_colour_and_kind_well_above_chance_at_short_range(
    near_crops: list[CropView],
) -> None:
    readings = [p3.read_crop(c.image) for c in near_crops]
    assert all(r.found for r in readings)
    colour = np.mean(
        [_top(r.logits["color"]) == c.colour for r, c in zip(readings, near_crops, strict=True)]
    )
    kind = np.mean(
        [_top(r.logits["kind"]) == c.kind for r, c in zip(readings, near_crops, strict=True)]
    )
    # chance: 1/5 and 1/7; measured on held-out crops (docs/world3d_perception.md) 0.98, 0.88
    assert colour >= 0.85
    assert kind >= 0.6
    assert all(0.0 <= r.quality <= 1.0 for r in readings)


def test_the_reader_sees_only_pixels(near_crops: list[CropView]) -> None:
    assert list(inspect.signature(p3.read_crop).parameters) == ["image"]
    # swapping red and blue turns a red object blue: the answer follows the pixels
    red = next(c for c in near_crops if c.colour == "red")
    swapped = np.ascontiguousarray(red.image[..., ::-1])
    assert _top(p3.read_crop(red.image).logits["color"]) == "red"
    assert _top(p3.read_crop(swapped).logits["color"]) == "blue"
    # an empty grey view has no object
    assert not p3.read_crop(np.full((64, 64, 3), 128, np.uint8)).found


def test_deterministic(engine: ModuleType) -> None:
    a = render_crops(3, ("cone",), ("green",), rng=np.random.default_rng(5))
    b = render_crops(3, ("cone",), ("green",), rng=np.random.default_rng(5))
    assert [x.image.tobytes() for x in a] == [y.image.tobytes() for y in b]
    assert p3.read_crop(a[0].image) == p3.read_crop(b[0].image)


def test_reference_temperatures_are_fitted(engine: ModuleType) -> None:
    ref = p3.reference(p3.REFERENCE_SEED, p3.REFERENCE_SIZE)
    grid = (float(p3._TEMPERATURES[0]), float(p3._TEMPERATURES[-1]))
    for fam in (ref.colour, ref.kind):
        assert grid[0] < fam.temperature < grid[1]  # an interior optimum, not a grid edge
        assert fam.loo_nll < np.log(len(fam.values))  # better than uniform


def test_embedded_vlm_reads_a_question_about_kind_with_the_3d_reader(
    near_crops: list[CropView],
) -> None:
    vocab = get_vocabulary("3d")
    attrs = [AttributeQuery(f.name, f.values) for f in vocab]
    vlm = EmbeddedVLM()
    c = near_crops[0]
    q = vlm.perceive(c.image, attrs)
    r = p3.read_crop(c.image)
    for a in attrs:
        assert q[a.name].sum() == pytest.approx(1.0)
        assert a.values[int(np.argmax(q[a.name]))] == _top(r.logits[a.name])
    # the same colour question without kind is the 2D reader's, as before
    colour_only = vlm.perceive(c.image, attrs[:1])["color"]
    assert colour_only.shape == (5,)


def test_check_perceivable_accepts_the_3d_vocabulary_and_refuses_others() -> None:
    vocab = get_vocabulary("3d")
    check_perceivable([AttributeQuery(f.name, f.values) for f in vocab])
    kind = AttributeQuery("kind", ("box", "teapot"))
    with pytest.raises(CapabilityError, match="cannot perceive kind 'teapot'") as exc:
        check_perceivable([kind])
    assert "\n" not in str(exc.value)
    with pytest.raises(CapabilityError, match="cannot perceive color 'orange' in a 3D crop"):
        check_perceivable([AttributeQuery("color", ("red", "orange")), vocab_kind(vocab)])
    with pytest.raises(CapabilityError, match="attribute 'shape' in a 3D crop"):
        check_perceivable([AttributeQuery("shape", ("circle", "square")), vocab_kind(vocab)])


def vocab_kind(vocab: object) -> AttributeQuery:
    fam = vocab["kind"]  # type: ignore[index]
    return AttributeQuery(fam.name, fam.values)


def test_a_colour_question_on_a_crop_is_read_in_3d(near_crops: list[CropView]) -> None:
    from vlmsearch.study.targets import make_target_set

    colour = AttributeQuery("color", p3.COLOURS_3D)
    shown = [p3.shows_floor(c.image) for c in near_crops]
    assert np.mean(shown) >= 0.9  # a crop cut at the frame's bottom may miss the floor
    assert [p3.reads_as_3d(c.image, [colour]) for c in near_crops] == shown
    flat = make_target_set(30, "default", seed=2)  # 2D views, orange among the colours
    assert not any(p3.shows_floor(r.image) for r in flat)
    shape = AttributeQuery("shape", ("circle", "square"))
    assert not p3.reads_as_3d(near_crops[0].image, [colour, shape])
    vlm = EmbeddedVLM()
    hits = [
        p3.COLOURS_3D[int(np.argmax(vlm.perceive(c.image, [colour])["color"]))] == c.colour
        for c in near_crops
    ]
    assert np.mean(hits) >= 0.85
