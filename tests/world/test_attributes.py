from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vlmsearch.errors import DescriptionError
from vlmsearch.world.attributes import (
    DEFAULT_VOCABULARY,
    PAPER_VOCABULARY,
    Description,
    get_vocabulary,
    parse_description,
)
from vlmsearch.world.vocabulary import Vocabulary


def test_default_vocabulary_values() -> None:
    v = DEFAULT_VOCABULARY
    assert v["color"].values == ("red", "blue", "green", "yellow", "purple", "orange")
    assert v["shape"].values == ("triangle", "circle", "square", "diamond", "hexagon", "star")
    assert v["pattern"].values == ("solid", "striped", "checkerboard", "dotted")


def test_paper_vocabulary_is_first_three() -> None:
    assert PAPER_VOCABULARY.n_combinations() == 27
    for fam, full in zip(PAPER_VOCABULARY, DEFAULT_VOCABULARY, strict=True):
        assert fam.values == full.values[:3]


def test_parse_full_description() -> None:
    d = parse_description("red striped triangle", DEFAULT_VOCABULARY)
    assert d.as_dict() == {"color": "red", "pattern": "striped", "shape": "triangle"}
    assert d.text() == "red striped triangle"


def test_parse_partial_and_case_and_fillers() -> None:
    d = parse_description("A Striped, TRIANGLE", DEFAULT_VOCABULARY)
    assert d.as_dict() == {"pattern": "striped", "shape": "triangle"}
    assert d.described == ("shape", "pattern")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("red fuzzy triangle", "unknown word 'fuzzy'"),
        ("red blue triangle", "contradictory"),
        ("", "names no attribute"),
        ("the a an", "names no attribute"),
        ("yellow star", "outside vocabulary 'paper'"),  # a colour, not in the paper's
    ],
)
def test_parse_errors_list_vocabulary(text: str, fragment: str) -> None:
    vocab = PAPER_VOCABULARY
    with pytest.raises(DescriptionError) as err:
        parse_description(text, vocab)
    assert fragment in str(err.value)


def test_unknown_word_lists_vocabulary() -> None:
    with pytest.raises(DescriptionError, match="color: red, blue, green"):
        parse_description("red fuzzy", PAPER_VOCABULARY)


def test_repeated_same_word_is_fine() -> None:
    assert parse_description("red red circle", PAPER_VOCABULARY).as_dict() == {
        "color": "red",
        "shape": "circle",
    }


def test_unknown_vocabulary() -> None:
    with pytest.raises(DescriptionError, match="known: default, paper, paper4, paper5"):
        get_vocabulary("huge")


def test_vocabulary_roundtrip() -> None:
    assert Vocabulary.from_dict(DEFAULT_VOCABULARY.to_dict()) == DEFAULT_VOCABULARY


@given(
    st.fixed_dictionaries(
        {},
        optional={f.name: st.sampled_from(f.values) for f in DEFAULT_VOCABULARY},
    ).filter(bool),
    st.randoms(),
)
def test_parse_roundtrip_any_order(mapping: dict[str, str], rnd) -> None:  # type: ignore[no-untyped-def]
    words = list(mapping.values())
    rnd.shuffle(words)
    d = parse_description(" ".join(words), DEFAULT_VOCABULARY)
    assert d.as_dict() == mapping
    assert d == Description.from_mapping(mapping, DEFAULT_VOCABULARY)
    assert parse_description(d.text(), DEFAULT_VOCABULARY) == d
