"""Vocabulary files: the shipped ones, a user one end to end (render -> perceive), and every
bad file the issue names failing with one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlmsearch.errors import DescriptionError
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import distribution_from_percept, percept_of
from vlmsearch.world import render
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY, get_vocabulary
from vlmsearch.world.colors import COLOR_RGB, color_rgb
from vlmsearch.world.parser import parse
from vlmsearch.world.vocabulary_file import builtin_vocabulary, load_vocabulary_file

GARDEN = Path(__file__).resolve().parents[1] / "fixtures" / "vocabularies" / "garden.toml"

GOOD = """name = "t"
[color]
values = ["red", "blue"]
[shape]
values = ["circle", "star"]
[pattern]
values = ["solid", "dotted"]
"""


def test_shipped_vocabularies_are_the_paper_and_default_ones() -> None:
    assert [f.values for f in DEFAULT_VOCABULARY] == [
        ("red", "blue", "green", "yellow", "purple", "orange"),
        ("triangle", "circle", "square", "diamond", "hexagon", "star"),
        ("solid", "striped", "checkerboard", "dotted"),
    ]
    assert [f.values for f in PAPER_VOCABULARY] == [f.values[:3] for f in DEFAULT_VOCABULARY]
    assert builtin_vocabulary("paper") == PAPER_VOCABULARY
    assert dict(DEFAULT_VOCABULARY["color"].rgb) == COLOR_RGB
    assert "crimson" in DEFAULT_VOCABULARY["color"].words("red")


def test_user_vocabulary_end_to_end_render_and_perceive() -> None:
    vocab = get_vocabulary(str(GARDEN))
    assert vocab["color"].values == ("red", "teal", "pink", "yellow")
    assert color_rgb("teal") == (0, 150, 150) and color_rgb("pink") == (0xE8, 0x44, 0x9A)
    d = parse("the turquoise starfish with spots", vocab).description
    assert d.as_dict() == {"color": "teal", "shape": "star", "pattern": "dotted"}
    q = AttributeQuery("color", vocab["color"].values)
    cfg = PerceptionConfig()
    for colour in vocab["color"].values:
        img = render(
            {"color": colour, "shape": "star", "pattern": "solid"}, np.random.default_rng(1)
        )
        p = distribution_from_percept(percept_of(img, cfg), q, cfg)
        assert vocab["color"].values[int(np.argmax(p))] == colour


def _write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "v.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (GOOD.replace('["red", "blue"]', '["red", "blue", "red"]'), "duplicate value 'red'"),
        (GOOD.replace('["red", "blue"]', '["red", "Red"]'), "duplicate value 'red'"),
        (GOOD.replace('["red", "blue"]', "[]"), "is empty"),
        (GOOD.replace('values = ["red", "blue"]', ""), "is empty"),
        (GOOD.replace('["red", "blue"]', '["red"]'), "at least two values"),
        (GOOD.replace('["red", "blue"]', '["red", "teal"]'), "needs an sRGB"),
        (GOOD + "[color.rgb]\nblue = [0, 0, 300]\n", "invalid colour"),
        (GOOD + '[color.rgb]\nblue = "#12345"\n', "invalid colour"),
        (GOOD + "[color.rgb]\nblue = [1, 2]\n", "invalid colour"),
        (
            GOOD.replace('["red", "blue"]', '["red", "grey"]')
            + "[color.rgb]\ngrey = [128, 128, 128]\n",
            "too grey",
        ),
        (
            GOOD.replace('["red", "blue"]', '["red", "rose"]')
            + "[color.rgb]\nrose = [215, 40, 50]\n",
            "apart in hue",
        ),
        (GOOD + "[color.rgb]\nred = [200, 0, 0]\n", "already means"),
        (
            GOOD.replace('["circle", "star"]', '["circle", "pentagon"]'),
            "cannot draw shape 'pentagon'",
        ),
        (GOOD.replace('["solid", "dotted"]', '["solid", "wavy"]'), "cannot draw pattern 'wavy'"),
        (GOOD + '[size]\nvalues = ["big", "small"]\n', "cannot draw size 'big'"),
        (GOOD + '[material]\nvalues = ["wood"]\n', "needs at least two values"),
        (GOOD + '[Material]\nvalues = ["wood", "metal"]\n', "bad attribute name"),
        (GOOD + '[material]\nvalues = ["wood", "red"]\n', "belongs to two attributes"),
        (GOOD + '[material]\nvalues = ["wood", "color"]\n', "name of another attribute"),
        (
            GOOD + "[material]\nvalues = [" + ", ".join(f'"m{i}"' for i in range(17)) + "]\n",
            "at most 16",
        ),
        (
            "name = 't'\n" + "".join(f'[f{i}]\nvalues = ["a{i}", "b{i}"]\n' for i in range(9)),
            "at most 8",
        ),
        ("name = 't'\n", "at least one attribute family"),
        (GOOD + '[color.synonyms]\nteal = ["aqua"]\n', "not one of its values"),
        (GOOD + '[color.synonyms]\nred = ["blue"]\n', "is itself a value"),
        (
            GOOD + '[shape.synonyms]\nstar = ["crimson"]\n[color.synonyms]\nred = ["crimson"]\n',
            "two attributes",
        ),
        ("name = 't'\n[color\n", "cannot read vocabulary"),
    ],
)
def test_bad_vocabulary_files(tmp_path: Path, text: str, fragment: str) -> None:
    with pytest.raises(DescriptionError) as err:
        load_vocabulary_file(_write(tmp_path, text))
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_file_and_unknown_name() -> None:
    with pytest.raises(DescriptionError, match="does not exist"):
        get_vocabulary("nowhere/none.toml")
    with pytest.raises(DescriptionError, match=r"or a \.toml file"):
        get_vocabulary("huge")


def test_taught_colours_leave_built_in_answers_and_fingerprints_alone() -> None:
    from vlmsearch.vlm.embedded.persistent import fingerprint
    from vlmsearch.world.colors import register_colors

    cfg = PerceptionConfig()
    q = AttributeQuery("color", PAPER_VOCABULARY["color"].values)
    rng = np.random.default_rng(4)
    images = [render({"color": c, "shape": "star", "pattern": "dotted"}, rng) for c in COLOR_RGB]
    before = [
        (
            distribution_from_percept(percept_of(i, cfg), q, cfg),
            fingerprint(percept_of(i, cfg), cfg),
        )
        for i in images
    ]
    register_colors({"test-rose": (230, 60, 110)})  # between red and purple in hue
    after = [
        (
            distribution_from_percept(percept_of(i, cfg), q, cfg),
            fingerprint(percept_of(i, cfg), cfg),
        )
        for i in images
    ]
    for (qa, fa), (qb, fb) in zip(before, after, strict=True):
        np.testing.assert_array_equal(qa, qb)
        assert fa == fb


def test_any_families_load_and_undrawn_ones_are_named(tmp_path: Path) -> None:
    """Families are data: a missing drawn family, a fourth and a fifth, one not drawn."""
    from vlmsearch.world.vocabulary_file import undrawn_families

    text = GOOD.replace('[pattern]\nvalues = ["solid", "dotted"]\n', "") + (
        '[size]\nvalues = ["small", "large"]\n'
        '["lid colour"]\nvalues = ["red lid", "blue lid"]\n'
        '[material]\nvalues = ["wooden", "metal", "plastic"]\n'
        '[material.synonyms]\nwooden = ["wood", "oak"]\n'
    )
    path = tmp_path / "five.toml"
    path.write_text(text)
    vocab = load_vocabulary_file(path)
    assert vocab.attribute_names[-3:] == ("size", "lid colour", "material")
    assert "pattern" not in vocab.attribute_names
    assert undrawn_families(vocab) == ("lid colour", "material")
    assert vocab["material"].words("wooden") == ("wood", "oak")
