"""The embedded description parser: free-form text -> per-attribute value weights.

Deterministic, no network. Tokens are matched longest-phrase-first against the
vocabulary's lexicon (`world.lexicon`); the grammar is a sequence of *terms*, each an
optional negation, then one or more values of one attribute joined by "or" (each value
optionally hedged: "reddish", "sort of red", "red-ish"). A term's weights are the union
(max) of its values' weights, complemented (1 - w) when negated; terms of one attribute
combine by intersection (min) and are scaled so the best value weighs 1. Word order is
free and filler is ignored. An unknown word within one edit (Damerau) of known words that
all mean the same is read as them; otherwise it is an error naming the nearest known words
(`lenient` drops it with a warning). See docs/descriptions.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Protocol

from vlmsearch.errors import DescriptionError
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, Description
from vlmsearch.world.lexicon import Lexicon, Meaning, build_lexicon, tokenize
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "HEDGE_WEIGHT",
    "DescriptionParser",
    "EmbeddedParser",
    "ParsedDescription",
    "edit_distance",
    "parse",
    "unknown_words",
]

#: Weight of a hedged colour's hue neighbours ("reddish": red 1, orange and purple 0.25).
HEDGE_WEIGHT = 0.25
#: Typos are corrected only in words at least this long (shorter ones are too ambiguous).
MIN_TYPO_LENGTH = 3
#: Longest word quoted in a message (and used to rank suggestions); longer ones are cut.
MAX_WORD_SHOWN = 40
#: With `lenient`, nearest-word suggestions for this many distinct dropped words; the rest
#: are noted without them (each suggestion costs an edit distance to every known word).
MAX_SUGGESTED = 20


@dataclass(frozen=True)
class ParsedDescription:
    """A parse: the description, what was read (corrections) and what was dropped."""

    text: str
    description: Description
    vocabulary: str
    parser: str = "embedded"
    warnings: tuple[str, ...] = field(default=())
    #: The words the parser kept (typos read as known words, dropped words left out): a
    #: text that parses to the same description without notes.
    kept: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "parser": self.parser,
            "vocabulary": self.vocabulary,
            "crisp": self.description.is_crisp,
            "canonical": self.description.text(),
            "weights": self.description.weights(),
            "warnings": list(self.warnings),
        }

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)


def edit_distance(a: str, b: str) -> int:
    """Optimal-string-alignment (Damerau-Levenshtein) distance: insert, delete, swap, transpose."""
    prev2: list[int] = []
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i] + [0] * len(b)
        for j, cb in enumerate(b, 1):
            cost = 0 if ca == cb else 1
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + cost)
            if i > 1 and j > 1 and ca == b[j - 2] and a[i - 2] == cb:
                cur[j] = min(cur[j], prev2[j - 2] + 1)
        prev2, prev = prev, cur
    return prev[len(b)]


def _nearest(word: str, lex: Lexicon, n: int = 3) -> list[str]:
    probe = word[:MAX_WORD_SHOWN]  # a 100 kB "word" is ranked by its start: bounded cost
    ranked = sorted(lex.content_words, key=lambda w: (edit_distance(probe, w), w))
    return ranked[:n]


def _shown(word: str, limit: int = MAX_WORD_SHOWN) -> str:
    """`word` quoted for a message, cut to `limit` characters (a message stays one line)."""
    return repr(word) if len(word) <= limit else repr(word[:limit]) + "..."


def _split_affix(token: str, lex: Lexicon) -> list[str] | None:
    """Split "unstriped" -> un striped, "nonsolid" -> non solid, "stripeless" -> without stripe."""
    for pre in ("non", "un"):
        rest = token[len(pre) :]
        if token.startswith(pre) and (m := lex.meaning_of_token(rest)) and m.kind == "value":
            return [pre, rest]
    if token.endswith("less"):
        rest = token[:-4]
        for cand in (rest, rest + "s", rest + "e"):
            if (m := lex.meaning_of_token(cand)) and m.kind == "value":
                return ["without", cand]
    return None


def _correct(
    tokens: list[str], lex: Lexicon, text: str, vocab: Vocabulary, lenient: bool
) -> tuple[list[str], list[str]]:
    """Tokens with unknown ones split (affixes), corrected (one edit) or, if lenient, dropped.

    Each distinct unknown word is looked at once (and noted once, however often it
    occurs), the one-edit candidates come from the lexicon's deletion index, and nearest-
    word suggestions are computed for the first MAX_SUGGESTED distinct dropped words only,
    so the time is linear in the text's length.
    """
    out: list[str] = []
    notes: list[str] = []
    seen: dict[str, list[str]] = {}  # distinct word -> what it reads as
    dropped = 0
    for tok in tokens:
        if tok in lex.tokens:
            out.append(tok)
            continue
        if tok in seen:
            out.extend(seen[tok])
            continue
        reading = _affix_or_typo(tok, lex)
        if reading is not None:
            words, note = reading
            if note:
                notes.append(note)
        elif not lenient:
            nearest = ", ".join(repr(w) for w in _nearest(tok, lex))
            raise DescriptionError(
                f"unknown word {_shown(tok)} in description {_shown(text, 200)}; nearest known "
                f"words: {nearest} (--lenient drops it); vocabulary: {vocab.describe()}"
            )
        else:
            words = []
            hint = (
                f" (nearest known words: {', '.join(repr(w) for w in _nearest(tok, lex))})"
                if dropped < MAX_SUGGESTED
                else ""
            )
            dropped += 1
            notes.append(f"dropped unknown word {_shown(tok)}{hint}")
        seen[tok] = words
        out.extend(words)
    return out, notes


def _affix_or_typo(tok: str, lex: Lexicon) -> tuple[list[str], str] | None:
    """An unknown token read as known words (affix split, or one edit) and the note, or None."""
    split = _split_affix(tok, lex)
    if split is not None:
        return split, ""
    near = (
        [t for t in lex.near_tokens(tok) if edit_distance(tok, t) == 1]
        if len(tok) >= MIN_TYPO_LENGTH
        else []
    )
    meanings = {lex.meaning_of_token(t) for t in near}
    if len(near) == 1 or (near and len(meanings) == 1 and None not in meanings):
        fix = sorted(near)[0]
        return [fix], f"read {tok!r} as {fix!r}"
    return None


def _match(tokens: list[str], lex: Lexicon) -> list[tuple[Meaning, str]]:
    """Longest-phrase-first segmentation into (meaning, words) items."""
    items: list[tuple[Meaning, str]] = []
    i = 0
    while i < len(tokens):
        for key in lex.by_first.get(tokens[i], ()):
            if tuple(tokens[i : i + len(key)]) == key:
                items.append((lex.phrases[key], " ".join(key)))
                i += len(key)
                break
        else:  # unreachable after _correct, kept as a guard
            raise DescriptionError(f"unknown word {tokens[i]!r}")
    return items


@dataclass
class _Group:
    """Values joined by "or", possibly negated: one term of the grammar."""

    negated: bool
    atoms: list[tuple[Meaning, bool, str]] = field(default_factory=list)  # meaning, hedged, words

    def words(self) -> str:
        body = " or ".join(w for _, _, w in self.atoms)
        return f"not {body}" if self.negated else body


def _terms(items: list[tuple[Meaning, str]], text: str) -> list[_Group]:
    groups: list[_Group] = []
    group: _Group | None = None
    negate = False
    hedge = False
    joined = False  # the last item was "or": the next value joins the open group
    for meaning, words in items:
        kind = meaning.kind
        if kind == "not":
            group, negate, joined = None, not negate, False
        elif kind == "hedge":
            hedge = True
        elif kind == "postfix_hedge":
            if group is not None and group.atoms:
                m, _, w = group.atoms[-1]
                group.atoms[-1] = (m, True, w + "ish")
        elif kind == "or":
            if group is None:
                raise DescriptionError(f"'or' without a value before it in {text!r}")
            joined = True
        elif kind == "and":
            group, joined = None, False
        elif kind in ("value", "hedged"):
            atom = (meaning, hedge or kind == "hedged", words)
            hedge = False
            if group is not None and joined:
                group.atoms.append(atom)
            else:
                group = _Group(negate, [atom])
                groups.append(group)
                negate = False
            joined = False
    if joined:
        raise DescriptionError(f"'or' without a value after it in {text!r}")
    if negate:
        raise DescriptionError(f"a negation without a value in {text!r}")
    return groups


def _group_weights(
    g: _Group, vocab: Vocabulary, lex: Lexicon, text: str
) -> tuple[str, dict[str, float]] | None:
    attrs = {m.attribute for m, _, _ in g.atoms}
    if len(attrs) > 1:
        raise DescriptionError(
            f"{g.words()!r} in {text!r} offers alternatives of different attributes "
            f"({', '.join(sorted(attrs))}); 'or' may only join values of one attribute"
        )
    (attr,) = attrs
    fam = vocab[attr]
    w = dict.fromkeys(fam.values, 0.0)
    for m, hedged, words in g.atoms:
        if m.outside:
            if g.negated:  # excluding a value the vocabulary cannot have excludes nothing
                continue
            raise DescriptionError(
                f"{words!r} in {text!r} is a {attr} outside vocabulary {vocab.name!r} "
                f"({attr}: {', '.join(fam.values)})"
            )
        for v in m.values:
            w[v] = 1.0
            if hedged and attr == "color":
                for o in lex.neighbours.get(v, ()):
                    w[o] = max(w[o], HEDGE_WEIGHT)
    if g.negated:
        if all(m.outside for m, _, _ in g.atoms):
            return None
        w = {v: 1.0 - x for v, x in w.items()}
    return attr, w


def _from_json(text: str, vocabulary: Vocabulary) -> ParsedDescription:
    """Weights given directly, as `parse --json` prints them: {"color": {"red": 1, ...}}."""
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):
        raise DescriptionError(
            f"description {text[:60]!r} starts with '{{' but is not JSON"
        ) from None
    if isinstance(data, dict) and isinstance(data.get("weights"), dict):
        data = data["weights"]  # a whole `parse --json` answer
    if not isinstance(data, dict) or not all(
        isinstance(w, dict) and all(isinstance(x, (int, float)) for x in w.values())
        for w in data.values()
    ):
        raise DescriptionError('JSON weights must look like {"color": {"red": 1.0, ...}, ...}')
    return ParsedDescription(
        text, Description.from_mapping(data, vocabulary), vocabulary.name, "weights", (), text
    )


def unknown_words(
    text: str,
    vocabulary: Vocabulary,
    *,
    background: Vocabulary | None = DEFAULT_VOCABULARY,
    all_typos: bool = False,
) -> tuple[str, ...]:
    """The distinct words of `text` the vocabulary does not cover, in text order.

    A word is covered when it is in the vocabulary's lexicon (values, synonyms, plurals,
    hedges, grammar words, filler, `background`'s values outside the vocabulary), splits
    into an affix and a value ("unstriped"), or is a one-edit typo `parse` reads as an
    attribute or grammar word ("stripd" -> striped). A typo reading of filler or of part
    of a phrase ("cap" as the filler "can", "lid" as the "mid" of "mid-sized") is not
    coverage: the word likely means something the vocabulary lacks. With `all_typos`,
    every typo reading `parse` makes counts (exactly the words `parse` fails on). Empty
    when every word is covered (JSON weights too).
    """
    if text.lstrip().startswith("{"):
        return ()
    lex = build_lexicon(vocabulary, background if background is not vocabulary else None)

    def covered(tok: str) -> bool:
        if tok in lex.tokens:
            return True
        reading = _affix_or_typo(tok, lex)
        if reading is None:
            return False
        meanings = [lex.meaning_of_token(w) for w in reading[0]]
        return all_typos or all(m is not None and m.kind != "filler" for m in meanings)

    return tuple(tok for tok in dict.fromkeys(tokenize(text)) if not covered(tok))


def parse(
    text: str,
    vocabulary: Vocabulary,
    *,
    lenient: bool = False,
    background: Vocabulary | None = DEFAULT_VOCABULARY,
) -> ParsedDescription:
    """Parse `text` against `vocabulary` into a `ParsedDescription` (module docstring).

    Text starting with "{" is taken as weights in JSON, as `vlmsearch vlm parse --json` prints
    them (the whole answer or its "weights"), e.g. an LLM parser's reading.

    `background`'s value words that `vocabulary` lacks are recognized as values outside
    it (an error in a positive slot, nothing when negated). Raises `DescriptionError` for
    a description naming no attribute, a contradiction, a value outside the vocabulary, an
    unknown word (unless `lenient`), "or" across attributes, or a dangling "or"/"not".
    """
    if text.lstrip().startswith("{"):
        return _from_json(text, vocabulary)
    lex = build_lexicon(vocabulary, background if background is not vocabulary else None)
    tokens, notes = _correct(tokenize(text), lex, text, vocabulary, lenient)
    groups = _terms(_match(tokens, lex), text)
    combined: dict[str, dict[str, float]] = {}
    sources: dict[str, list[str]] = {}
    for g in groups:
        got = _group_weights(g, vocabulary, lex, text)
        if got is None:
            continue
        attr, w = got
        sources.setdefault(attr, []).append(g.words())
        old = combined.get(attr)
        combined[attr] = w if old is None else {v: min(old[v], w[v]) for v in w}
    if not combined:
        raise DescriptionError(
            f"description {text!r} names no attribute; vocabulary: {vocabulary.describe()}"
        )
    for attr, w in combined.items():
        if max(w.values()) <= 0.0:
            raise DescriptionError(
                f"contradictory description {text!r}: no {attr} is "
                f"{' and '.join(repr(s) for s in sources[attr])}"
            )
    description = Description.from_mapping(combined, vocabulary)
    return ParsedDescription(
        text, description, vocabulary.name, "embedded", tuple(notes), " ".join(tokens)
    )


class DescriptionParser(Protocol):
    """What both parsers offer: text and a vocabulary in, a `ParsedDescription` out."""

    @property
    def name(self) -> str: ...

    def parse(self, text: str, vocabulary: Vocabulary) -> ParsedDescription: ...


@dataclass(frozen=True)
class EmbeddedParser:
    """The embedded parser behind the `DescriptionParser` interface (`parse` above)."""

    lenient: bool = False
    name: str = "embedded"

    def parse(self, text: str, vocabulary: Vocabulary) -> ParsedDescription:
        return parse(text, vocabulary, lenient=self.lenient)
