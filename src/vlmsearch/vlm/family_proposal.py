"""Families from the description: an LLM proposes the attribute families a vocabulary lacks.

"the small wooden box with a red lid" on the default vocabulary (colour, shape, pattern)
has three words it cannot place: *small*, *wooden* and *lid*. A *family proposal* request
asks an OpenAI-compatible model to extend the vocabulary: the system prompt holds the rules
and the current vocabulary (one JSON line, as the parser request's), the user message the
description, and a strict JSON schema (`family_schema`, name `FAMILY_SCHEMA_NAME`). The
answer lists the new families, each with its values (the described one and plausible
alternatives the robot could meet) and synonyms, reads the description over every family
(existing and new, as the parser answer does) and reports a ``problem`` (null or one
sentence). It is checked against the schema (`jsonschema`), then against the vocabulary
rules by building the merged vocabulary with `vocabulary_from_toml` (one place for every
rule: a word in two families, too many values or families, a bad word, a size the renderer
cannot draw), then the weights as a parser answer (`read_parser_answer`). A failing answer
is a `FamilyProposalError` carrying the raw text, never repaired.

When the embedded parser reads every word of the description (`parser.unknown_words` is
empty), no proposal is needed: `vlmsearch vlm parse --parser llm` then sends today's parser
request.

`vlmsearch vlm serve` answers proposal requests itself (`answer_family_request`) with a
deterministic stand-in for an LLM: a small built-in table of the attribute families a
household-robot description uses (`STAND_IN_FAMILIES`: size, material, finish) and part
colours ("red lid" -> a family "lid colour" of "<colour> lid" for the vocabulary's colours,
`PART_WORDS`). It places each unknown word in the family it belongs to and reads the
description with the embedded parser over the merged vocabulary; a word that fits no
family of the table is a ``problem`` naming it. It exists so the tests run the proposal
over real HTTP with no model and no network. A real LLM proposes freely: any family name,
any values, within the same schema and rules.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from vlmsearch.errors import DescriptionError
from vlmsearch.vlm.description_llm import (
    LLMParseError,
    parser_schema,
    prompt_vocabulary,
    read_parser_answer,
    vocabulary_line,
)
from vlmsearch.world.attributes import DEFAULT_VOCABULARY
from vlmsearch.world.lexicon import tokenize
from vlmsearch.world.parser import ParsedDescription, parse, unknown_words
from vlmsearch.world.vocabulary import MAX_FAMILIES, MAX_VALUES, AttributeFamily, Vocabulary
from vlmsearch.world.vocabulary_file import DRAWABLE, vocabulary_from_toml
from vlmsearch.world.vocabulary_toml import vocabulary_to_data

__all__ = [
    "FAMILY_MAX_TOKENS",
    "FAMILY_SCHEMA_NAME",
    "PART_WORDS",
    "STAND_IN_FAMILIES",
    "FamilyProposal",
    "FamilyProposalError",
    "answer_family_request",
    "family_messages",
    "family_schema",
    "is_family_request",
    "propose_families",
    "read_family_answer",
]

#: The JSON-schema name that marks a family-proposal request.
FAMILY_SCHEMA_NAME = "vlmsearch_families"
#: Output tokens a proposal may take: new families with values and synonyms, then weights
#: for every value of every family, is a few times a parser answer (800).
FAMILY_MAX_TOKENS = 4000

_RULES = f"""You extend a vocabulary of attribute families so that it covers a user's
description of one object, then read the description over the extended vocabulary. The
vocabulary (the JSON line below) gives each family's values and synonyms; do not change or
extend its families. For each word of the description that describes the object but is
not in the vocabulary, propose a NEW family under "families": a short lower-case "name"
("size", "material", "lid colour"), "values" (at least 2, at most {MAX_VALUES}: the value the
description names plus plausible alternatives the robot could meet) and "synonyms" (for a
value, other words a person may use for it). Values and synonyms are lower-case words:
letters, digits, '-' and single spaces ("red lid" is one value). No word may belong to two
families or repeat a word of the vocabulary; at most {MAX_FAMILIES} families in all. Families
the renderer draws keep its values: {{drawable}}. Then read the description as the
description parser does: in "attributes", for every existing family "mentioned" and a
weight in [0, 1] for every value, and in each new family "mentioned" and "weights" (a weight
for every value): 1 = fully acceptable, 0 = excluded; synonyms count, negation excludes, "or"
allows several values. Set "problem" to null, or to one sentence when a word fits no family
or the text contradicts itself (then "families" may be empty)."""


class FamilyProposalError(LLMParseError):
    """A family-proposal answer that fails the schema or the vocabulary rules (`raw` kept)."""


@dataclass(frozen=True)
class FamilyProposal:
    """An accepted proposal: the merged vocabulary, its new families, the description read."""

    #: The vocabulary's families then the new ones, built by `vocabulary_from_toml`.
    vocabulary: Vocabulary
    #: The new families (their names are `names`), in the answer's order.
    families: tuple[AttributeFamily, ...]
    #: The description as the model read it over `vocabulary` (parser ``"llm"``).
    parsed: ParsedDescription
    #: The description's words the original vocabulary lacked (`parser.unknown_words`).
    unknown: tuple[str, ...]
    raw: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.families)


# -- the request ------------------------------------------------------------------------


def _drawable_rule(vocabulary: Vocabulary) -> str:
    own = set(vocabulary.attribute_names)
    parts = [
        f"{name} ({', '.join(values)})"
        for name, values in DRAWABLE.items()
        if values is not None and name not in own
    ]
    return "; ".join(parts) if parts else "none left to propose"


def family_schema(vocabulary: Vocabulary) -> dict[str, Any]:
    """The strict JSON schema of a proposal answer for `vocabulary` (every key required).

    Strict structured output allows no free-form maps, so the new families (names not known
    in advance) are a list, their synonyms and weights lists of ``{value, words}`` and
    ``{value, weight}``; the existing families' weights have the parser answer's shape.
    """

    def obj(props: dict[str, Any]) -> dict[str, Any]:
        return {
            "type": "object",
            "properties": props,
            "required": list(props),
            "additionalProperties": False,
        }

    words = {"type": "array", "items": {"type": "string"}}
    family = obj(
        {
            "name": {"type": "string"},
            "values": words,
            "synonyms": {
                "type": "array",
                "items": obj({"value": {"type": "string"}, "words": words}),
            },
            "mentioned": {"type": "boolean"},
            "weights": {
                "type": "array",
                "items": obj({"value": {"type": "string"}, "weight": {"type": "number"}}),
            },
        }
    )
    return obj(
        {
            "families": {"type": "array", "items": family},
            "attributes": parser_schema(vocabulary)["properties"]["attributes"],
            "problem": {"type": ["string", "null"]},
        }
    )


def family_messages(text: str, vocabulary: Vocabulary) -> list[dict[str, Any]]:
    """The chat messages of one proposal request (the vocabulary line as the parser's)."""
    rules = _RULES.replace("{drawable}", _drawable_rule(vocabulary))
    system = f"{rules}\n{vocabulary_line(vocabulary)}"
    return [{"role": "system", "content": system}, {"role": "user", "content": text}]


# -- the answer -------------------------------------------------------------------------


def _schema_errors(data: object, schema: dict[str, Any]) -> str | None:
    """The first schema violation of `data` as "at PATH: MESSAGE", or None."""
    try:
        import jsonschema
    except ImportError:  # pragma: no cover - an install without the openai extra
        raise DescriptionError(
            "checking a family proposal needs jsonschema: pip install 'vlmsearch[openai]'"
        ) from None
    validator = jsonschema.Draft202012Validator(schema)
    error = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if error is None:
        return None
    where = "/".join(str(p) for p in error.absolute_path) or "the top"
    message = error.message if len(error.message) <= 160 else error.message[:160] + "..."
    return f"at {where}: {message}"


def _pairs(items: list[dict[str, Any]], key: str, what: str, raw: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if item["value"] in out:
            raise FamilyProposalError(f"{what} list {item['value']!r} twice", raw)
        out[item["value"]] = item[key]
    return out


def read_family_answer(
    raw: str, vocabulary: Vocabulary, text: str, *, name: str | None = None
) -> FamilyProposal:
    """Check a proposal answer: schema, vocabulary rules, weights; the merged vocabulary.

    `name` names the merged vocabulary (default ``<vocabulary>+proposed``). Raises
    `FamilyProposalError` (with `raw`) for an answer that is not JSON, fails the schema,
    breaks a vocabulary rule or gives bad weights; a `problem` the model reports is a
    `DescriptionError` with its sentence.
    """
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError):
        raise FamilyProposalError("the family proposal is not JSON", raw) from None
    bad = _schema_errors(data, family_schema(vocabulary))
    if bad is not None:
        raise FamilyProposalError(f"the family proposal fails its schema {bad}", raw)
    problem = data["problem"]
    if problem:
        raise DescriptionError(
            f"the LLM proposes no families for {text!r}: {' '.join(problem.split())}"
        )
    table = vocabulary_to_data(vocabulary)
    existing = set(vocabulary.attribute_names)
    proposed: list[tuple[str, list[str], dict[str, Any], bool]] = []
    for fam in data["families"]:
        fam_name = fam["name"]  # checked as given (`vocabulary_from_toml`), not repaired
        if fam_name in existing or fam_name in table:
            raise FamilyProposalError(
                f"the proposal's family {fam_name!r} is already in the vocabulary", raw
            )
        if fam_name == "name":
            raise FamilyProposalError("a family may not be called 'name'", raw)
        synonyms = _pairs(fam["synonyms"], "words", f"the synonyms of {fam_name!r}", raw)
        entry: dict[str, Any] = {"values": fam["values"]}
        if synonyms:
            entry["synonyms"] = synonyms
        table[fam_name] = entry
        weights = _pairs(fam["weights"], "weight", f"the weights of {fam_name!r}", raw)
        proposed.append((fam_name, fam["values"], weights, fam["mentioned"]))
        existing.add(fam_name)
    merged_name = name if name is not None else f"{vocabulary.name}+proposed"
    try:
        merged = vocabulary_from_toml(table, merged_name, "the proposed vocabulary")
    except DescriptionError as exc:
        raise FamilyProposalError(f"the proposal breaks a vocabulary rule: {exc}", raw) from None
    attributes = dict(data["attributes"])
    for fam_name, values, weights, mentioned in proposed:
        fam = merged[fam_name]
        if set(weights) != set(values):
            odd = sorted(set(weights) ^ set(values))
            raise FamilyProposalError(
                f"the weights of {fam_name!r} do not match its values ({odd[0]!r})", raw
            )
        # the values as `vocabulary_from_toml` wrote them (lower case, single spaces)
        by_value = {clean: weights[given] for given, clean in zip(values, fam.values, strict=True)}
        attributes[fam_name] = {"mentioned": mentioned, "weights": by_value}
    answer = json.dumps({"attributes": attributes, "problem": None})
    try:
        description = read_parser_answer(answer, merged, text)
    except LLMParseError as exc:
        raise FamilyProposalError(f"the proposal's reading fails: {exc.reason}", raw) from None
    new = tuple(merged[p[0]] for p in proposed)
    return FamilyProposal(
        merged,
        new,
        ParsedDescription(text, description, merged.name, "llm"),
        unknown_words(text, vocabulary),
        raw,
    )


def propose_families(
    backend: Any, text: str, vocabulary: Vocabulary, *, name: str | None = None
) -> FamilyProposal:
    """Ask `backend` (an `OpenAIBackend`: any compatible server) for the families `text` needs.

    Sent whether or not the vocabulary covers the text; `vlmsearch vlm parse` asks only
    when `parser.unknown_words` finds words it lacks.
    """
    if not hasattr(backend, "complete_json"):
        raise DescriptionError(
            f"the family proposal needs an OpenAI-compatible backend, not {backend.name!r}"
        )
    raw = backend.complete_json(
        family_messages(text, vocabulary),
        FAMILY_SCHEMA_NAME,
        family_schema(vocabulary),
        max_tokens=FAMILY_MAX_TOKENS,
    )
    return read_family_answer(raw, vocabulary, text, name=name)


# -- the server's side: a deterministic stand-in for an LLM ------------------------------

#: The attribute families the server's stand-in knows: family -> value -> synonyms. Common
#: words of a household-robot description; "size" keeps the renderer's values
#: (`vocabulary_file.DRAWABLE`). A real LLM is not limited to these.
STAND_IN_FAMILIES: dict[str, dict[str, tuple[str, ...]]] = {
    "size": {
        "small": ("little", "tiny", "smallish", "mini"),
        "medium": ("medium-sized", "mid-sized", "midsize", "average-sized", "middle-sized"),
        "large": ("big", "huge", "large-sized", "biggish", "sizeable"),
    },
    "material": {
        "wooden": ("wood", "timber", "oak", "pine"),
        "metal": ("metallic", "steel", "iron", "aluminium", "aluminum", "brass", "copper"),
        "plastic": ("plasticky", "acrylic"),
        "glass": ("glassy", "crystal"),
        "fabric": ("cloth", "cotton", "wool", "woollen", "woolen", "textile", "linen"),
        "paper": ("cardboard", "card", "papery"),
        "stone": ("stony", "marble", "granite"),
        "ceramic": ("porcelain", "clay", "pottery", "earthenware"),
    },
    "finish": {
        "shiny": ("glossy", "polished", "gleaming", "shining"),
        "matte": ("matt", "dull", "frosted"),
    },
}
#: Parts whose colour a description gives ("a red lid"): the stand-in proposes the family
#: "<part> colour" of "<colour> <part>" for every colour of the vocabulary.
PART_WORDS = ("lid", "cap", "handle", "strap", "label", "knob")


def is_family_request(body: object) -> bool:
    """True for a chat-completions body carrying the family proposal's JSON schema."""
    if not isinstance(body, dict):
        return False
    fmt = body.get("response_format")
    spec = fmt.get("json_schema") if isinstance(fmt, dict) else None
    return isinstance(spec, dict) and spec.get("name") == FAMILY_SCHEMA_NAME


def _words(vocabulary: Vocabulary) -> set[str]:
    return {w for f in vocabulary for v in f.values for w in (v, *f.words(v))}


def _colour_of(word: str, colours: AttributeFamily) -> str | None:
    for v in colours.values:
        if word == v or word in colours.words(v):
            return v
    return None


def _part_family(part: str, colours: AttributeFamily, taken: set[str]) -> AttributeFamily:
    values = tuple(f"{c} {part}" for c in colours.values)
    synonyms = tuple(
        (f"{c} {part}", tuple(w for s in colours.words(c) if (w := f"{s} {part}") not in taken))
        for c in colours.values
    )
    return AttributeFamily(f"{part} colour", values, tuple((v, w) for v, w in synonyms if w))


def _table_family(name: str, taken: set[str]) -> AttributeFamily | None:
    spec = {v: s for v, s in STAND_IN_FAMILIES[name].items() if v not in taken}
    if len(spec) < 2:
        return None
    synonyms = tuple((v, tuple(w for w in s if w not in taken)) for v, s in spec.items())
    return AttributeFamily(name, tuple(spec), tuple((v, w) for v, w in synonyms if w))


def _stand_in(text: str, vocabulary: Vocabulary) -> tuple[list[AttributeFamily], str | None]:
    """The families the table gives the description's unknown words, or a problem."""
    unknown = set(unknown_words(text, vocabulary))
    typos = unknown - set(unknown_words(text, vocabulary, all_typos=True))  # parse reads them
    tokens = tokenize(text)
    colours = vocabulary["color"] if "color" in vocabulary.attribute_names else None
    palette = colours or DEFAULT_VOCABULARY["color"]
    # Without a colour family the colour word before a part is unknown too: the part's.
    consumed = {
        i
        for i, tok in enumerate(tokens[:-1])
        if colours is None and tok in unknown and tokens[i + 1] in PART_WORDS
        if _colour_of(tok, palette) is not None
    }
    families: list[AttributeFamily] = []
    taken = _words(vocabulary)
    for i, tok in enumerate(tokens):
        if tok not in unknown or i in consumed:
            continue
        fam: AttributeFamily | None = None
        if tok in PART_WORDS:
            before = tokens[i - 1] if i > 0 else ""
            if _colour_of(before, palette) is None or (colours is None and i - 1 not in consumed):
                if tok in typos:
                    continue  # "a box with a cap": read as the embedded parser reads it
                return families, f"the word {tok!r} names a part, but no colour of it comes first"
            fam = _part_family(tok, palette, taken)
        else:
            home = next((n for n, t in STAND_IN_FAMILIES.items() if tok in _table_words(t)), None)
            if home is None and tok in typos:
                continue  # a typo the embedded parser reads ("teh" as "the")
            if home is None:
                return families, f"the word {tok!r} fits no attribute family the server knows"
            if home in vocabulary.attribute_names:
                return families, f"the word {tok!r} is a {home} the vocabulary's {home} lacks"
            fam = _table_family(home, taken)
            if fam is None:
                return families, f"the word {tok!r} is a {home}, but its values are taken"
        if fam.name in {f.name for f in families}:
            continue
        families.append(fam)
        taken |= {w for v in fam.values for w in (v, *fam.words(v))}
    return families, None


def _table_words(spec: Mapping[str, tuple[str, ...]]) -> set[str]:
    return {w for v, s in spec.items() for w in (v, *s)}


def answer_family_request(body: dict[str, Any]) -> str:
    """The stand-in's JSON answer to a proposal request (module docstring): no model.

    The vocabulary comes from the prompt's VOCABULARY line (a malformed request is a
    `DescriptionError`, HTTP 400); the weights are the embedded parser's reading over the
    merged vocabulary, or a ``problem`` when it cannot read the text.
    """
    vocabulary, text = prompt_vocabulary(body)

    def reply(
        families: list[AttributeFamily], weights: dict[str, dict[str, float]]
    ) -> dict[str, Any]:
        return {
            "families": [
                {
                    "name": f.name,
                    "values": list(f.values),
                    "synonyms": [{"value": v, "words": list(w)} for v, w in f.synonyms],
                    "mentioned": f.name in weights,
                    "weights": [
                        {"value": v, "weight": float(weights.get(f.name, {}).get(v, 0.0))}
                        for v in f.values
                    ],
                }
                for f in families
            ],
            "attributes": {
                f.name: {
                    "mentioned": f.name in weights,
                    "weights": {v: float(weights.get(f.name, {}).get(v, 0.0)) for v in f.values},
                }
                for f in vocabulary
            },
        }

    families, problem = _stand_in(text, vocabulary)
    if problem is not None:
        return json.dumps({**reply([], {}), "problem": problem})
    try:
        merged = Vocabulary(vocabulary.name, (*vocabulary.families, *families))
        weights = parse(text, merged, background=DEFAULT_VOCABULARY).description.weights()
    except DescriptionError as exc:
        return json.dumps({**reply([], {}), "problem": " ".join(str(exc).split())})
    return json.dumps({**reply(families, weights), "problem": None})
