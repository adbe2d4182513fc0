"""The LLM description parser: ask an OpenAI-compatible model for per-attribute value weights.

The request is text only: a system prompt with the rules and the vocabulary (as one JSON
line, so any model and our own server read the same thing), the description as the user
message, and a strict JSON schema (`parser_schema`): per attribute ``mentioned`` and a
weight in [0, 1] for every value, plus ``problem`` (null, or why the text cannot be read).
The answer is validated against the vocabulary (`read_parser_answer`); one that fails is an
`LLMParseError` carrying the raw text, counted on the parser, never guessed or repaired.

`vlmsearch vlm serve` answers such requests itself (`answer_parser_request`) with the embedded
parser on the vocabulary in the prompt, so the LLM path runs over real HTTP in the tests.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from vlmsearch.errors import DescriptionError
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, Description
from vlmsearch.world.parser import ParsedDescription, parse
from vlmsearch.world.vocabulary import AttributeFamily, Vocabulary

__all__ = [
    "PARSER_SCHEMA_NAME",
    "LLMDescriptionParser",
    "LLMParseError",
    "answer_parser_request",
    "is_parser_request",
    "parser_messages",
    "parser_schema",
    "prompt_vocabulary",
    "read_parser_answer",
    "vocabulary_line",
]

#: The JSON-schema name that marks a description-parser request.
PARSER_SCHEMA_NAME = "vlmsearch_description"
_VOCAB_TAG = "VOCABULARY: "

_RULES = """You turn a user's free-form description of one object into acceptable attribute
values. For every attribute give "mentioned" (true if the text constrains it) and a weight in
[0, 1] for every value: 1 = fully acceptable, 0 = excluded. Synonyms count ("crimson" is red);
negation excludes ("not blue": every other value 1, blue 0); "or" allows several values (each 1);
a hedge ("reddish") gives the named value 1 and its nearest hues 0.25. Unmentioned attributes:
mentioned false, every weight 0. Set "problem" to null, or to one sentence when the text names
no attribute, contradicts itself ("red and blue") or uses a word you cannot place."""


class LLMParseError(DescriptionError):
    """An LLM parser answer that fails validation; `raw` is the text the model sent."""

    def __init__(self, message: str, raw: str) -> None:
        short = raw if len(raw) <= 200 else raw[:200] + "..."
        super().__init__(f"{message}; raw answer: {short!r}")
        self.raw = raw
        #: The message without the raw answer.
        self.reason = message


def _vocab_json(vocabulary: Vocabulary) -> dict[str, Any]:
    return {
        "attributes": {
            f.name: {"values": list(f.values), "synonyms": {v: list(w) for v, w in f.synonyms}}
            for f in vocabulary
        }
    }


def parser_schema(vocabulary: Vocabulary) -> dict[str, Any]:
    """The strict JSON schema of an answer for `vocabulary` (every key required)."""
    attrs = {
        f.name: {
            "type": "object",
            "properties": {
                "mentioned": {"type": "boolean"},
                "weights": {
                    "type": "object",
                    "properties": {v: {"type": "number"} for v in f.values},
                    "required": list(f.values),
                    "additionalProperties": False,
                },
            },
            "required": ["mentioned", "weights"],
            "additionalProperties": False,
        }
        for f in vocabulary
    }
    return {
        "type": "object",
        "properties": {
            "attributes": {
                "type": "object",
                "properties": attrs,
                "required": list(attrs),
                "additionalProperties": False,
            },
            "problem": {"type": ["string", "null"]},
        },
        "required": ["attributes", "problem"],
        "additionalProperties": False,
    }


def vocabulary_line(vocabulary: Vocabulary) -> str:
    """The system prompt's VOCABULARY line (`prompt_vocabulary` reads it back)."""
    return f"{_VOCAB_TAG}{json.dumps(_vocab_json(vocabulary), sort_keys=True)}"


def parser_messages(text: str, vocabulary: Vocabulary) -> list[dict[str, Any]]:
    """The chat messages of one parser request."""
    system = f"{_RULES}\n{vocabulary_line(vocabulary)}"
    return [{"role": "system", "content": system}, {"role": "user", "content": text}]


def read_parser_answer(raw: str, vocabulary: Vocabulary, text: str) -> Description:
    """Validate an answer against the vocabulary; `LLMParseError` (with `raw`) if it fails.

    A valid answer that reports a `problem` raises `DescriptionError` with it.
    """
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError):
        raise LLMParseError("the LLM parser's answer is not JSON", raw) from None
    if not isinstance(data, dict) or set(data) != {"attributes", "problem"}:
        raise LLMParseError("the answer needs exactly 'attributes' and 'problem'", raw)
    problem = data["problem"]
    if problem is not None and not isinstance(problem, str):
        raise LLMParseError("'problem' must be a string or null", raw)
    attrs = data["attributes"]
    if not isinstance(attrs, dict) or set(attrs) != set(vocabulary.attribute_names):
        raise LLMParseError(
            f"'attributes' must name exactly {', '.join(vocabulary.attribute_names)}", raw
        )
    if problem:
        raise DescriptionError(f"the LLM parser cannot read {text!r}: {' '.join(problem.split())}")
    found: dict[str, dict[str, float]] = {}
    for fam in vocabulary:
        entry = attrs[fam.name]
        if not isinstance(entry, dict) or set(entry) != {"mentioned", "weights"}:
            raise LLMParseError(f"{fam.name!r} needs exactly 'mentioned' and 'weights'", raw)
        weights = entry["weights"]
        if not isinstance(entry["mentioned"], bool) or not isinstance(weights, Mapping):
            raise LLMParseError(f"{fam.name!r}: 'mentioned' must be a bool, 'weights' a map", raw)
        if set(weights) != set(fam.values):
            bad = sorted(set(weights) ^ set(fam.values))
            raise LLMParseError(f"{fam.name!r} weights do not match its values ({bad[0]!r})", raw)
        for v, w in weights.items():
            if (
                isinstance(w, bool)
                or not isinstance(w, (int, float))
                or not math.isfinite(w)
                or not 0.0 <= w <= 1.0
            ):
                raise LLMParseError(f"weight of {fam.name} {v!r} is {w!r}, not in [0, 1]", raw)
        if entry["mentioned"]:
            if max(float(w) for w in weights.values()) <= 0.0:
                raise LLMParseError(f"{fam.name!r} is mentioned but every weight is 0", raw)
            found[fam.name] = {v: float(w) for v, w in weights.items()}
    if not found:
        raise LLMParseError("the answer mentions no attribute and reports no problem", raw)
    return Description.from_mapping(found, vocabulary)


class LLMDescriptionParser:
    """Parse descriptions by asking `backend` (an `OpenAIBackend`: any compatible server).

    `failures` counts answers that failed validation (each raised `LLMParseError`). It
    implements `world.parser.DescriptionParser`, like `world.parser.EmbeddedParser`.
    """

    name = "llm"

    def __init__(self, backend: Any) -> None:
        if not hasattr(backend, "complete_json"):
            raise DescriptionError(
                f"the LLM parser needs an OpenAI-compatible backend, not {backend.name!r}"
            )
        self.backend = backend
        self.failures = 0
        self.requests = 0

    def parse(self, text: str, vocabulary: Vocabulary) -> ParsedDescription:
        self.requests += 1
        raw = self.backend.complete_json(
            parser_messages(text, vocabulary), PARSER_SCHEMA_NAME, parser_schema(vocabulary)
        )
        try:
            description = read_parser_answer(raw, vocabulary, text)
        except LLMParseError:
            self.failures += 1
            raise
        return ParsedDescription(text, description, vocabulary.name, "llm")


# -- the server's side ----------------------------------------------------------------------


def is_parser_request(body: object) -> bool:
    """True for a chat-completions body carrying the parser's JSON schema."""
    if not isinstance(body, dict):
        return False
    fmt = body.get("response_format")
    spec = fmt.get("json_schema") if isinstance(fmt, dict) else None
    return isinstance(spec, dict) and spec.get("name") == PARSER_SCHEMA_NAME


def _strings(x: object) -> bool:
    return isinstance(x, list) and all(isinstance(v, str) for v in x)


def prompt_vocabulary(body: dict[str, Any]) -> tuple[Vocabulary, str]:
    """The vocabulary of the prompt's VOCABULARY line and the user text.

    Every shape is checked (a string where a list belongs would otherwise be read as its
    characters), so a malformed request is a `DescriptionError` (HTTP 400), never a 500.
    """
    messages = body.get("messages")
    if not isinstance(messages, list) or not messages:
        raise DescriptionError("the parser request's 'messages' must be a non-empty list")
    system: list[str] = []
    user: list[str] = []
    for msg in messages:
        if not isinstance(msg, dict):
            raise DescriptionError("each of the parser request's 'messages' must be an object")
        content = msg.get("content")
        if isinstance(content, str):
            (system if msg.get("role") in ("system", "developer") else user).append(content)
    line = next((ln for s in system for ln in s.splitlines() if ln.startswith(_VOCAB_TAG)), None)
    if line is None:
        raise DescriptionError("the parser request has no VOCABULARY line")
    malformed = DescriptionError("the parser request's VOCABULARY line is malformed")
    try:
        spec = json.loads(line[len(_VOCAB_TAG) :])["attributes"]
    except (ValueError, KeyError, TypeError, RecursionError):  # RecursionError: deep nesting
        raise malformed from None
    if not isinstance(spec, dict) or not spec:
        raise malformed
    families = []
    for a, d in spec.items():
        synonyms = d.get("synonyms", {}) if isinstance(d, dict) else None
        if (
            not isinstance(d, dict)
            or not _strings(d.get("values"))
            or not isinstance(synonyms, dict)
            or not all(_strings(w) for w in synonyms.values())
        ):
            raise malformed
        try:
            syn = tuple((v, tuple(w)) for v, w in synonyms.items())
            families.append(AttributeFamily(a, tuple(d["values"]), syn))
        except DescriptionError:
            raise malformed from None
    try:
        return Vocabulary("prompt", tuple(families)), "\n".join(user)
    except DescriptionError:
        raise malformed from None


def answer_parser_request(body: dict[str, Any]) -> str:
    """The JSON answer text the embedded parser gives a parser request (a `problem` on errors)."""
    vocabulary, text = prompt_vocabulary(body)
    empty = {
        f.name: {"mentioned": False, "weights": dict.fromkeys(f.values, 0.0)} for f in vocabulary
    }
    try:
        d = parse(text, vocabulary, background=DEFAULT_VOCABULARY).description
    except DescriptionError as exc:
        return json.dumps({"attributes": empty, "problem": str(exc)})
    weights = d.weights()
    out = {
        f.name: {
            "mentioned": f.name in weights,
            "weights": {v: float(weights.get(f.name, {}).get(v, 0.0)) for v in f.values},
        }
        for f in vocabulary
    }
    return json.dumps({"attributes": out, "problem": None})
