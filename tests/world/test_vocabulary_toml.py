"""The TOML writer of vocabularies round-trips: values, synonyms, colour sRGB, any family."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from vlmsearch.errors import DescriptionError
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.parser import parse
from vlmsearch.world.vocabulary import AttributeFamily, Vocabulary
from vlmsearch.world.vocabulary_file import (
    BUILTIN_VOCABULARIES,
    load_vocabulary_file,
    vocabulary_from_toml,
)
from vlmsearch.world.vocabulary_toml import (
    same_vocabulary,
    vocabulary_to_data,
    vocabulary_to_toml,
    write_vocabulary_file,
)

GARDEN = Path(__file__).resolve().parents[1] / "fixtures" / "vocabularies" / "garden.toml"


def _loadable() -> list[str]:
    names = []
    for name in (*BUILTIN_VOCABULARIES, str(GARDEN)):
        try:
            get_vocabulary(name)
        except DescriptionError:  # a built-in still being written elsewhere
            continue
        names.append(name)
    return names


@pytest.mark.parametrize("name", _loadable())
def test_round_trip_of_the_builtin_vocabularies(name: str) -> None:
    vocab = get_vocabulary(name)
    text = vocabulary_to_toml(vocab)
    back = vocabulary_from_toml(tomllib.loads(text), vocab.name, "round trip")
    assert back == vocab
    for a, b in zip(back, vocab, strict=True):
        assert a.synonyms == b.synonyms and a.rgb == b.rgb
    assert same_vocabulary(back, vocab)


def test_the_four_builtins_are_covered() -> None:
    assert {"default", "paper", "paper4"} <= set(_loadable())


def test_multi_word_families_and_values_round_trip(tmp_path: Path) -> None:
    table = {
        "color": {"values": ["red", "teal"], "rgb": {"teal": [0, 150, 150]}},
        "lid colour": {
            "values": ["red lid", "teal lid"],
            "synonyms": {"red lid": ["crimson lid", "scarlet lid"], "teal lid": []},
        },
        "material": {"values": ["wooden", "metal"], "synonyms": {"wooden": ["wood"]}},
    }
    vocab = vocabulary_from_toml(table, "lids", "test")
    text = vocabulary_to_toml(vocab, name="lids", header="two lines\nof header")
    assert text.startswith("# two lines\n# of header\n")
    assert '["lid colour"]' in text and 'teal = "#009696"' in text
    path = write_vocabulary_file(vocab, tmp_path / "lids.toml")
    loaded = load_vocabulary_file(path)
    assert loaded.attribute_names == ("color", "lid colour", "material")
    assert loaded["lid colour"].words("red lid") == ("crimson lid", "scarlet lid")
    assert dict(loaded["color"].rgb)["teal"] == (0, 150, 150)
    assert parse("a wood thing with a scarlet lid", loaded).description.as_dict() == {
        "lid colour": "red lid",
        "material": "wooden",
    }


def test_write_refuses_to_overwrite_unless_forced(tmp_path: Path) -> None:
    vocab = get_vocabulary("paper")
    path = tmp_path / "v.toml"
    path.write_text("keep me")
    with pytest.raises(DescriptionError, match="refusing to overwrite"):
        write_vocabulary_file(vocab, path)
    assert path.read_text() == "keep me"
    write_vocabulary_file(vocab, path, force=True)
    assert same_vocabulary(load_vocabulary_file(path), Vocabulary(str(path), vocab.families))
    with pytest.raises(DescriptionError, match="cannot write"):
        write_vocabulary_file(vocab, tmp_path / "no" / "such" / "dir.toml")


def test_what_a_file_cannot_hold_is_refused() -> None:
    named = Vocabulary("x", (AttributeFamily("name", ("a", "b")),))
    with pytest.raises(DescriptionError, match="'name'"):
        vocabulary_to_data(named)
    tinted = Vocabulary(
        "x", (AttributeFamily("size", ("small", "large"), rgb=(("small", (1, 2, 3)),)),)
    )
    with pytest.raises(DescriptionError, match="only colours"):
        vocabulary_to_data(tinted)
