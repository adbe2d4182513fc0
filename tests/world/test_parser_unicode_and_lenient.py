"""The description parser on text beyond plain ASCII and on long garbage (issue 25, §4).

NFKC first, so fullwidth words are the words they look like (a fullwidth "not" negates);
a word in another script is an unknown word like any other (an error, or dropped with
--lenient); and --lenient is linear in the text, with one warning per distinct word.
"""

from __future__ import annotations

import json

import pytest

from vlmsearch.cli import main
from vlmsearch.errors import DescriptionError
from vlmsearch.world import parser as parser_module
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY
from vlmsearch.world.lexicon import Lexicon, build_lexicon, tokenize
from vlmsearch.world.parser import MAX_SUGGESTED, parse


def _lexicon() -> Lexicon:
    return build_lexicon(PAPER_VOCABULARY, DEFAULT_VOCABULARY)


def _weights(text: str, **kw: bool) -> dict[str, dict[str, float]]:
    return parse(text, PAPER_VOCABULARY, **kw).description.weights()


@pytest.mark.parametrize(
    ("wide", "plain"),
    [
        ("red triangle, ｎｏｔ striped", "red triangle, not striped"),
        ("ＲＥＤ ＴＲＩＡＮＧＬＥ", "red triangle"),
        ("red ﬁgure, circle", "red figure, circle"),  # the fi ligature
    ],
)
def test_fullwidth_and_compatibility_forms_read_as_plain_words(wide: str, plain: str) -> None:
    assert tokenize(wide) == tokenize(plain)
    assert _weights(wide) == _weights(plain)


def test_a_fullwidth_negation_is_not_lost(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["parse", "red triangle, ｎｏｔ striped", "--vocabulary", "paper", "--json"]) == 0
    pattern = json.loads(capsys.readouterr().out)["weights"]["pattern"]
    assert pattern == {"solid": 1.0, "checkerboard": 1.0}  # striped excluded


@pytest.mark.parametrize("word", ["красный", "rosé", "赤い"])
def test_a_non_ascii_word_is_an_unknown_word(word: str) -> None:
    with pytest.raises(DescriptionError, match=f"unknown word '{word}'"):
        parse(f"{word} triangle", PAPER_VOCABULARY)
    got = parse(f"{word} triangle", PAPER_VOCABULARY, lenient=True)
    assert got.description.as_dict() == {"shape": "triangle"}
    assert got.warnings == (
        f"dropped unknown word '{word}' (nearest known words: "
        + ", ".join(repr(w) for w in parser_module._nearest(word, _lexicon()))
        + ")",
    )


def test_lenient_warns_once_per_distinct_word_in_100_kb() -> None:
    text = "red triangle " + "blorp " * 17_000  # 100 kB of one unknown word
    assert len(text) > 100_000
    got = parse(text, PAPER_VOCABULARY, lenient=True)
    assert len(got.warnings) == 1 and "'blorp'" in got.warnings[0]
    assert got.kept == "red triangle"
    words = [f"zq{i}x" for i in range(200)]  # 200 distinct unknown words, cycled to 100 kB
    text = "red triangle " + " ".join(words * 90)
    got = parse(text, PAPER_VOCABULARY, lenient=True)
    assert len(text) > 100_000 and len(got.warnings) == 200
    assert [w.split("'")[1] for w in got.warnings] == words  # each once, in order
    assert sum("nearest known words" in w for w in got.warnings) == MAX_SUGGESTED


def test_lenient_work_does_not_grow_with_repetition(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = parser_module.edit_distance

    def counting(a: str, b: str) -> int:
        calls.append(1)
        return real(a, b)

    monkeypatch.setattr(parser_module, "edit_distance", counting)
    text = "red triangle blorp sircel tirangle wobbly "
    parse(text, PAPER_VOCABULARY, lenient=True)
    once = len(calls)
    calls.clear()
    parse(text * 2_000, PAPER_VOCABULARY, lenient=True)
    assert len(calls) == once  # each distinct word is looked at once


def test_a_huge_word_is_cut_in_messages() -> None:
    with pytest.raises(DescriptionError) as err:
        parse("red " + "x" * 100_000, PAPER_VOCABULARY)
    assert len(str(err.value)) < 600
    got = parse("red triangle " + "x" * 100_000, PAPER_VOCABULARY, lenient=True)
    assert len(got.warnings) == 1 and len(got.warnings[0]) < 200


def test_cli_lenient_prints_one_warning_per_distinct_word(
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = "red triangle " + "blorp glarp " * 9_000
    assert main(["parse", text, "--vocabulary", "paper", "--lenient"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("warning: dropped unknown word") for line in err)
