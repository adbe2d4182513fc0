"""Families from the description over real HTTP: the openai client asks `vlmsearch serve`'s
app on 127.0.0.1 (its deterministic stand-in for an LLM) to propose the families a
description needs; the merged vocabulary is written, reloaded and read by the embedded
parser. Answers failing the schema or a vocabulary rule (a fault hook sends them) are
`FamilyProposalError`s carrying the raw text."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.cli import main
from vlmsearch.errors import DescriptionError
from vlmsearch.vlm.client.openai_backend import OpenAIBackend
from vlmsearch.vlm.description_llm import LLMParseError
from vlmsearch.vlm.family_proposal import (
    FAMILY_SCHEMA_NAME,
    FamilyProposalError,
    answer_family_request,
    family_messages,
    family_schema,
    is_family_request,
    propose_families,
    read_family_answer,
)
from vlmsearch.vlm.serve.server import ServerThread
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY, get_vocabulary
from vlmsearch.world.parser import parse, unknown_words
from vlmsearch.world.vocabulary import Vocabulary
from vlmsearch.world.vocabulary_file import load_vocabulary_file, vocabulary_from_toml
from vlmsearch.world.vocabulary_toml import same_vocabulary

MODEL = "vlmsearch-test"  # the model `serve` (tests/vlm/conftest.py) answers to
BOX = "the small wooden box with a red lid"


def _backend(srv: ServerThread) -> OpenAIBackend:
    return OpenAIBackend(MODEL, base_url=srv.base_url, max_retries=0)


def _body(text: str, vocabulary: Any = DEFAULT_VOCABULARY) -> dict[str, Any]:
    return {
        "model": MODEL,
        "messages": family_messages(text, vocabulary),
        "response_format": {
            "type": "json_schema",
            "json_schema": {"name": FAMILY_SCHEMA_NAME, "schema": family_schema(vocabulary)},
        },
    }


def _stand_in(text: str, vocabulary: Any = DEFAULT_VOCABULARY) -> dict[str, Any]:
    return dict(json.loads(answer_family_request(_body(text, vocabulary))))


def test_the_box_gets_size_material_and_lid_colour_over_http(
    serve: Callable[..., ServerThread], tmp_path: Path
) -> None:
    assert unknown_words(BOX, DEFAULT_VOCABULARY) == ("small", "wooden", "lid")
    proposal = propose_families(_backend(serve()), BOX, DEFAULT_VOCABULARY)
    assert proposal.names == ("size", "material", "lid colour")
    assert proposal.vocabulary.attribute_names == (
        "color",
        "shape",
        "pattern",
        "size",
        "material",
        "lid colour",
    )
    lid = proposal.vocabulary["lid colour"]
    assert lid.values == tuple(f"{c} lid" for c in DEFAULT_VOCABULARY["color"].values)
    assert "crimson lid" in lid.words("red lid")
    assert proposal.vocabulary["size"].values == ("small", "medium", "large")
    assert len(proposal.vocabulary["material"].values) >= 2
    assert proposal.parsed.parser == "llm"
    assert proposal.parsed.description.as_dict() == {
        "shape": "square",
        "size": "small",
        "material": "wooden",
        "lid colour": "red lid",
    }
    # the embedded parser reads the sentence the same over the proposed vocabulary
    assert parse(BOX, proposal.vocabulary).description == proposal.parsed.description


def test_the_cli_writes_a_vocabulary_the_embedded_parser_reads(
    serve: Callable[..., ServerThread], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    srv = serve()
    out_file = tmp_path / "box.toml"
    argv = ["parse", BOX, "--parser", "llm", "--model", MODEL, "--base-url", srv.base_url]
    assert main([*argv, "--write-vocabulary", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "size: small, medium, large" in out
    assert "material: wooden, metal" in out
    assert "lid colour: red lid, blue lid" in out
    assert "-> small wooden red lid square" in out and f"wrote {out_file}" in out
    loaded = load_vocabulary_file(out_file)
    assert loaded.attribute_names[3:] == ("size", "material", "lid colour")
    embedded = parse(BOX, loaded).description
    assert embedded.as_dict() == {
        "shape": "square",
        "size": "small",
        "material": "wooden",
        "lid colour": "red lid",
    }
    # the same through the CLI, embedded parser, --vocabulary FILE
    assert main(["parse", BOX, "--vocabulary", str(out_file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["weights"] == embedded.weights()
    # the LLM's reading with --json names the proposed families
    assert main([*argv, "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert list(got["proposed_families"]) == ["size", "material", "lid colour"]
    assert got["weights"] == embedded.weights()
    # an existing file is kept unless --force
    before = out_file.read_text()
    assert main([*argv, "--write-vocabulary", str(out_file)]) == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and len(err.strip().splitlines()) == 1
    assert out_file.read_text() == before
    assert main([*argv, "--write-vocabulary", str(out_file), "--force"]) == 0
    assert same_vocabulary(load_vocabulary_file(out_file), loaded)


def test_a_covered_description_asks_no_proposal(
    serve: Callable[..., ServerThread], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seen: list[str] = []

    def spy(body: dict[str, Any]) -> None:
        seen.append(body["response_format"]["json_schema"]["name"])

    srv = serve(fault=spy)
    out_file = tmp_path / "same.toml"
    argv = ["parse", "a crimson box", "--parser", "llm", "--model", MODEL]
    assert main([*argv, "--base-url", srv.base_url, "--write-vocabulary", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "no families proposed" in out and "-> red square" in out
    assert seen == ["vlmsearch_description"]  # today's parser request only
    # nothing proposed: the file holds the vocabulary as it was
    written = load_vocabulary_file(out_file)
    assert same_vocabulary(written, Vocabulary(str(out_file), DEFAULT_VOCABULARY.families))


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["parse", BOX, "--write-vocabulary", "x.toml"], "needs --parser llm"),
        (["parse", "red box", "--force"], "--force applies to --write-vocabulary"),
    ],
)
def test_cli_usage_errors(
    argv: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1


def test_a_word_no_family_fits_is_a_problem(
    serve: Callable[..., ServerThread], capsys: pytest.CaptureFixture[str]
) -> None:
    answer = _stand_in("the fluffy box")
    assert answer["families"] == [] and "'fluffy'" in answer["problem"]
    with pytest.raises(DescriptionError, match="fluffy") as err:
        propose_families(_backend(serve()), "the fluffy box", DEFAULT_VOCABULARY)
    assert not isinstance(err.value, LLMParseError)
    assert "'lid'" in _stand_in("a box with a lid")["problem"]  # a part with no colour
    srv = serve()
    argv = ["parse", "the fluffy box", "--parser", "llm", "--model", MODEL]
    assert main([*argv, "--base-url", srv.base_url]) == 2
    err_text = capsys.readouterr().err
    assert "fluffy" in err_text and len(err_text.strip().splitlines()) == 1


def test_the_stand_in_is_deterministic_and_respects_the_vocabulary() -> None:
    assert _stand_in(BOX) == _stand_in(BOX)
    # paper4 has a size family: "small" is known, "wooden" and "lid" are not
    paper4 = get_vocabulary("paper4")
    answer = _stand_in(BOX, paper4)
    assert [f["name"] for f in answer["families"]] == ["material", "lid colour"]
    lid = answer["families"][1]
    assert lid["values"] == ["red lid", "blue lid", "green lid"]
    assert answer["attributes"]["size"]["weights"] == {"small": 1.0, "medium": 0.0, "large": 0.0}
    # a size word the vocabulary's own size family lacks is not a new family
    two_sizes = vocabulary_from_toml(
        {"shape": {"values": ["square", "circle"]}, "size": {"values": ["small", "large"]}},
        "two",
        "test",
    )
    answer = _stand_in("a tiny square", two_sizes)
    assert answer["families"] == [] and "'tiny' is a size" in answer["problem"]
    assert "fits no attribute family" in _stand_in("a gigantic box", paper4)["problem"]
    assert is_family_request(_body(BOX)) and not is_family_request({"messages": []})


def test_a_malformed_proposal_request_is_a_400(serve: Callable[..., ServerThread]) -> None:
    import httpx

    srv = serve()
    body = _body(BOX)
    body["messages"] = [{"role": "system", "content": "no vocabulary here"}]
    reply = httpx.post(f"{srv.base_url}/chat/completions", json=body, timeout=10.0)
    assert reply.status_code == 400 and "VOCABULARY" in reply.text


# -- answers failing the schema or the rules -------------------------------------------------


def _good() -> dict[str, Any]:
    return _stand_in(BOX)


def _schema_breaks() -> list[tuple[dict[str, Any], str]]:
    cases = []
    a = _good()
    del a["families"][0]["synonyms"]
    cases.append((a, "'synonyms' is a required property"))
    a = _good()
    a["families"][0]["colour"] = "red"
    cases.append((a, "Additional properties"))
    a = _good()
    a["families"][1]["values"] = "wooden"
    cases.append((a, "is not of type 'array'"))
    a = _good()
    a["attributes"]["color"]["weights"]["pink"] = 1.0
    cases.append((a, "Additional properties"))
    a = _good()
    a["problem"] = 3
    cases.append((a, "is not of type"))
    a = _good()
    del a["attributes"]["shape"]
    cases.append((a, "'shape' is a required property"))
    return cases


def _rule_breaks() -> list[tuple[dict[str, Any], str]]:
    cases = []
    a = _good()
    a["families"][1]["values"].append("red")  # a colour of the vocabulary
    a["families"][1]["weights"].append({"value": "red", "weight": 0.0})
    cases.append((a, "belongs to two attributes"))
    a = _good()
    many = [f"wood {i}" for i in range(20)]
    a["families"][1]["values"] = ["wooden", *many]
    a["families"][1]["weights"] += [{"value": v, "weight": 0.0} for v in many]
    cases.append((a, "at most 16"))
    a = _good()
    a["families"][1]["values"] = ["wooden"]
    a["families"][1]["weights"] = [{"value": "wooden", "weight": 1.0}]
    cases.append((a, "at least two values"))
    a = _good()
    a["families"][1]["values"][1] = "metal!"
    a["families"][1]["weights"][1]["value"] = "metal!"
    cases.append((a, "bad word"))
    a = _good()
    a["families"][0]["values"] = ["small", "gigantic"]
    a["families"][0]["weights"] = [
        {"value": "small", "weight": 1.0},
        {"value": "gigantic", "weight": 0.0},
    ]
    a["families"][0]["synonyms"] = []
    cases.append((a, "cannot draw size 'gigantic'"))
    a = _good()
    extra = copy.deepcopy(a["families"][1])
    for i in range(3):
        fam = copy.deepcopy(extra)
        fam["name"] = f"extra {i}"
        fam["values"] = [f"x{i}a", f"x{i}b"]
        fam["synonyms"] = []
        fam["mentioned"] = False
        fam["weights"] = [{"value": v, "weight": 0.0} for v in fam["values"]]
        a["families"].append(fam)
    cases.append((a, "at most 8"))
    a = _good()
    a["families"][0]["name"] = "color"
    cases.append((a, "already in the vocabulary"))
    a = _good()
    a["families"][0]["name"] = "Size"
    cases.append((a, "bad attribute name 'Size'"))
    a = _good()
    a["families"][2]["name"] = "material"
    cases.append((a, "'material' is already in the vocabulary"))
    a = _good()
    a["families"][1]["weights"][0]["value"] = "oak"
    cases.append((a, "do not match its values"))
    a = _good()
    a["families"][1]["weights"][0]["weight"] = 2.0
    cases.append((a, "not in [0, 1]"))
    a = _good()
    a["families"][1]["synonyms"].append({"value": "oak", "words": ["x"]})
    cases.append((a, "synonyms for 'oak'"))
    return cases


@pytest.mark.parametrize(("answer", "fragment"), [*_schema_breaks(), *_rule_breaks()])
def test_bad_answers_are_typed_errors_with_the_raw_text(
    answer: dict[str, Any], fragment: str
) -> None:
    raw = json.dumps(answer)
    with pytest.raises(FamilyProposalError) as err:
        read_family_answer(raw, DEFAULT_VOCABULARY, BOX)
    assert fragment in str(err.value) and err.value.raw == raw
    assert isinstance(err.value, LLMParseError)


def test_the_good_answer_reads() -> None:
    got = read_family_answer(json.dumps(_good()), DEFAULT_VOCABULARY, BOX, name="box")
    assert got.vocabulary.name == "box" and got.unknown == ("small", "wooden", "lid")


def test_a_bad_answer_over_http_is_a_typed_error_and_a_one_line_cli_error(
    serve: Callable[..., ServerThread], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for answer, fragment in (
        ("Sure! Size, material and lid colour.", "not JSON"),
        (json.dumps(_schema_breaks()[0][0]), "fails its schema"),
        (json.dumps(_rule_breaks()[0][0]), "breaks a vocabulary rule"),
    ):
        srv = serve(fault=lambda body, a=answer: a)
        with pytest.raises(FamilyProposalError, match=fragment) as err:
            propose_families(_backend(srv), BOX, DEFAULT_VOCABULARY)
        assert err.value.raw == answer
        out_file = tmp_path / "never.toml"
        argv = ["parse", BOX, "--parser", "llm", "--model", MODEL, "--base-url", srv.base_url]
        assert main([*argv, "--write-vocabulary", str(out_file)]) == 2
        err_text = capsys.readouterr().err
        assert fragment in err_text and len(err_text.strip().splitlines()) == 1
        assert not out_file.exists()


def test_the_schema_is_strict() -> None:
    def walk(node: Any) -> Iterator[dict[str, Any]]:
        if isinstance(node, dict):
            if node.get("type") == "object":
                yield node
            for v in node.values():
                yield from walk(v)
        elif isinstance(node, list):
            for v in node:
                yield from walk(v)

    objects = list(walk(family_schema(PAPER_VOCABULARY)))
    assert objects
    for node in objects:
        assert node["additionalProperties"] is False
        assert sorted(node["required"]) == sorted(node["properties"])


def test_an_answer_proposing_nothing_is_read_over_the_old_vocabulary(
    serve: Callable[..., ServerThread], capsys: pytest.CaptureFixture[str]
) -> None:
    answer = _good()
    answer["families"] = []
    answer["attributes"]["shape"]["mentioned"] = True
    answer["attributes"]["shape"]["weights"]["square"] = 1.0
    raw = json.dumps(answer)
    got = read_family_answer(raw, DEFAULT_VOCABULARY, BOX)
    assert got.names == () and got.parsed.description.as_dict() == {"shape": "square"}
    srv = serve(fault=lambda body: raw)
    argv = ["parse", BOX, "--parser", "llm", "--model", MODEL, "--base-url", srv.base_url]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "no families proposed by the model (the vocabulary lacks 'small'" in captured.out
    assert "warning: the embedded parser cannot read it" in captured.err


def test_unknown_words_and_typos() -> None:
    # "stripd" is a typo of a value: covered; "cap" reads only as the filler "can": not
    assert unknown_words("a stripd box with a red cap", DEFAULT_VOCABULARY) == ("cap",)
    assert unknown_words("a stripd box with a red cap", DEFAULT_VOCABULARY, all_typos=True) == ()
    assert unknown_words("a crimson box", DEFAULT_VOCABULARY) == ()
    # the stand-in proposes the part, and reads a typo it has no family for as the parser does
    answer = _stand_in("teh box with a red cap")
    assert answer["problem"] is None
    assert [f["name"] for f in answer["families"]] == ["cap colour"]
    got = read_family_answer(json.dumps(answer), DEFAULT_VOCABULARY, "teh box with a red cap")
    assert got.parsed.description.as_dict() == {"shape": "square", "cap colour": "red cap"}
    assert _stand_in("teh red box")["families"] == []
    # without a colour family the colour word before a part belongs to the part
    shapes = vocabulary_from_toml(
        {"shape": {"values": ["square", "circle"], "synonyms": {"square": ["box"]}}}, "s", "t"
    )
    answer = _stand_in("a box with a crimson lid", shapes)
    assert answer["problem"] is None and answer["families"][0]["name"] == "lid colour"
    assert "'red'" in _stand_in("a red box", shapes)["problem"]
