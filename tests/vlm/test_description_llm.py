"""The LLM description parser over real HTTP: the openai client talks to `vlmsearch serve`'s
app on 127.0.0.1, which answers parser requests with the embedded parser; bad answers (a
fault hook rewrites them) are typed errors with the raw text, counted, never guessed."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.errors import DescriptionError
from vlmsearch.vlm.client.openai_backend import OpenAIBackend
from vlmsearch.vlm.description_llm import (
    LLMDescriptionParser,
    LLMParseError,
    parser_schema,
    read_parser_answer,
)
from vlmsearch.vlm.serve.server import ServerThread
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY, get_vocabulary
from vlmsearch.world.parser import parse

MODEL = "vlmsearch-test"  # the model `serve` (tests/vlm/conftest.py) answers to
GARDEN = Path(__file__).resolve().parents[1] / "fixtures" / "vocabularies" / "garden.toml"


def _parser(srv: ServerThread) -> LLMDescriptionParser:
    return LLMDescriptionParser(OpenAIBackend(MODEL, base_url=srv.base_url, max_retries=0))


@pytest.mark.parametrize(
    "text",
    [
        "the crimson stripy three-sided thing",
        "a red triangle that is not striped",
        "red or orange, with dots",
        "a reddish star",
        "neither blue nor green, chequered box",
    ],
)
def test_llm_parser_over_http_agrees_with_the_embedded_one(
    serve: Callable[..., ServerThread], text: str
) -> None:
    parser = _parser(serve())
    got = parser.parse(text, DEFAULT_VOCABULARY)
    assert got.parser == "llm"
    assert got.description == parse(text, DEFAULT_VOCABULARY).description
    assert parser.requests == 1 and parser.failures == 0


def test_llm_parser_reads_a_user_vocabulary(serve: Callable[..., ServerThread]) -> None:
    vocab = get_vocabulary(str(GARDEN))
    got = _parser(serve()).parse("an aqua twinkly thing with freckles", vocab)
    assert got.description.as_dict() == {"color": "teal", "shape": "star", "pattern": "dotted"}


def test_a_problem_the_model_reports_is_a_description_error(
    serve: Callable[..., ServerThread],
) -> None:
    parser = _parser(serve())
    with pytest.raises(DescriptionError, match="contradictory") as err:
        parser.parse("red and blue", PAPER_VOCABULARY)
    assert not isinstance(err.value, LLMParseError) and parser.failures == 0


@pytest.mark.parametrize(
    ("answer", "fragment"),
    [
        ("Sure! It is the red one.", "not JSON"),
        ('{"attributes": {}}', "exactly 'attributes' and 'problem'"),
        ('{"attributes": {"color": {}}, "problem": null}', "must name exactly"),
    ],
)
def test_answers_failing_validation_are_typed_and_counted(
    serve: Callable[..., ServerThread], answer: str, fragment: str
) -> None:
    parser = _parser(serve(fault=lambda body: answer))
    with pytest.raises(LLMParseError) as err:
        parser.parse("red triangle", PAPER_VOCABULARY)
    assert fragment in str(err.value) and err.value.raw == answer
    assert answer[:40] in str(err.value)
    assert parser.failures == 1


def _answer(**over: object) -> dict[str, object]:
    attrs = {
        f.name: {"mentioned": False, "weights": dict.fromkeys(f.values, 0.0)}
        for f in PAPER_VOCABULARY
    }
    attrs["color"] = {"mentioned": True, "weights": {"red": 1.0, "blue": 0.0, "green": 0.0}}
    out: dict[str, object] = {"attributes": attrs, "problem": None}
    out.update(over)
    return out


def test_validation_against_the_vocabulary() -> None:
    ok = _answer()
    assert read_parser_answer(json.dumps(ok), PAPER_VOCABULARY, "red").as_dict() == {"color": "red"}
    bad_cases = []
    a = _answer()
    a["attributes"]["color"]["weights"]["purple"] = 1.0  # type: ignore[index]
    bad_cases.append((a, "do not match its values"))
    a = _answer()
    a["attributes"]["color"]["weights"]["red"] = 1.5  # type: ignore[index]
    bad_cases.append((a, "not in [0, 1]"))
    a = _answer()
    a["attributes"]["color"]["weights"]["red"] = True  # type: ignore[index]
    bad_cases.append((a, "not in [0, 1]"))
    a = _answer()
    a["attributes"]["color"]["weights"]["red"] = 0.0  # type: ignore[index]
    bad_cases.append((a, "every weight is 0"))
    a = _answer()
    a["attributes"]["color"]["mentioned"] = False  # type: ignore[index]
    bad_cases.append((a, "mentions no attribute"))
    bad_cases.append((_answer(problem=3), "string or null"))
    for answer, fragment in bad_cases:
        with pytest.raises(LLMParseError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
            read_parser_answer(json.dumps(answer), PAPER_VOCABULARY, "x")


def test_schema_requires_every_value() -> None:
    s = parser_schema(PAPER_VOCABULARY)
    color = s["properties"]["attributes"]["properties"]["color"]
    assert color["properties"]["weights"]["required"] == ["red", "blue", "green"]


def test_parse_cli_with_the_llm_parser(
    serve: Callable[..., ServerThread], capsys: pytest.CaptureFixture[str]
) -> None:
    srv = serve()
    argv = ["parse", "a crimson three-sided thing", "--parser", "llm", "--json"]
    assert main([*argv, "--model", MODEL, "--base-url", srv.base_url]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parser"] == "llm"
    assert out["weights"] == {"color": {"red": 1.0}, "shape": {"triangle": 1.0}}
    bad = serve(fault=lambda body: "no")
    assert main([*argv, "--model", MODEL, "--base-url", bad.base_url]) == 2
    err = capsys.readouterr().err
    assert "not JSON" in err and "raw answer: 'no'" in err and len(err.strip().splitlines()) == 1
