"""The embedded description parser's lexicon: phrases (token tuples) -> meanings.

Built from a vocabulary (values, their synonyms and plural forms, colour hedges such as
"reddish"; a value it shares with the built-in default vocabulary keeps the default's words
too) plus the grammar's operator words (negation, disjunction, conjunction, hedges)
and filler. Value words of the built-in default vocabulary that the given vocabulary lacks
are kept as *outside* meanings, so "orange" in the paper vocabulary is reported as a colour
outside the vocabulary rather than as an unknown word.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field

from vlmsearch.world.colors import color_hue_deg, color_rgb
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "FILLER",
    "HEDGE_NEIGHBOUR_MAX_DEG",
    "Lexicon",
    "Meaning",
    "build_lexicon",
    "tokenize",
]

#: Words that carry no attribute ("please find the ... one", "thing", "object", "shape").
FILLER = frozenset(
    """a an the this that these those one ones thing things object objects shape shapes
    shaped item items figure figures piece pieces symbol icon token form forms please
    find locate look looking search searching seek get show fetch grab spot go me i we
    you want need like would could can should for to of in on at with which who whose is
    are be it its it's has have having some any either something anything color colour
    colored coloured pattern pattern's kind type sort style light dark pale bright deep
    vivid also just exactly there here somewhere around target my our that's one's plus
    sided cornered pointed""".split()  # noqa: SIM905
)
#: Negation words; phrases below add "anything but", "other than", ...
_NOT_WORDS = """not no non without isn't isnt aren't arent doesn't doesnt never neither nor except
    excluding lacking un""".split()  # noqa: SIM905
_NOT_PHRASES = (
    ("anything", "but"),
    ("anything", "except"),
    ("other", "than"),
    ("rather", "than"),
    ("but", "not"),
    ("and", "not"),
    ("is", "not"),
    ("that", "is", "not"),
    ("does", "not"),
    ("free", "of"),
)
_OR_WORDS = ("or", "/")
_AND_WORDS = ("and", "but", "&", "while", "yet")
_HEDGE_WORDS = ("somewhat", "mostly", "roughly", "slightly", "rather", "kinda", "sorta", "almost")
_HEDGE_PHRASES = (("sort", "of"), ("kind", "of"), ("more", "or", "less"), ("a", "bit"))
#: Colour hedges reach the nearest colour on each side of the hue circle within this angle.
HEDGE_NEIGHBOUR_MAX_DEG = 90.0


#: A word is a run of Unicode letters and digits (optionally 's, 't, ...): a word in another
#: script is a word too, read (or refused) like an unknown English one, never skipped.
_TOKEN = re.compile(r"[^\W_]+(?:'[^\W\d_]+)?|/|&")


def tokenize(text: str) -> list[str]:
    """Lower-case word tokens; hyphens split words ("three-sided" -> three, sided); '/' kept.

    The text is NFKC-normalized first, so fullwidth or ligature forms ("ｎｏｔ", "ﬁgure") read
    as the plain words they look like.
    """
    t = unicodedata.normalize("NFKC", text).lower().replace("\u2019", "'").replace("-", " ")
    return _TOKEN.findall(t)


@dataclass(frozen=True)
class Meaning:
    """What a phrase means: kind is value, hedged, not, or, and, hedge, postfix_hedge, filler.

    A value meaning names its attribute and value set; `outside` marks values of the default
    vocabulary this vocabulary lacks. A hedged meaning ("reddish") names one colour value.
    """

    kind: str
    attribute: str = ""
    values: tuple[str, ...] = ()
    outside: bool = False


@dataclass(frozen=True)
class Lexicon:
    """Phrases of one vocabulary, longest first per first token, and its content words."""

    phrases: dict[tuple[str, ...], Meaning]
    by_first: dict[str, tuple[tuple[str, ...], ...]]
    tokens: frozenset[str]
    content_words: tuple[str, ...]
    neighbours: dict[str, tuple[str, ...]]
    #: Every token and each of its one-deletion variants -> the tokens it comes from: the
    #: tokens one edit from a word share one of these keys with it (`near_tokens`).
    deletions: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: Length of the longest token (no longer word is one edit from any).
    max_token_len: int = 0

    def near_tokens(self, word: str) -> list[str]:
        """Candidate tokens within one edit of `word` (a superset: check the distance).

        O(len(word)) lookups instead of an edit distance to every token, so a parse stays
        linear in the length of its text.
        """
        if len(word) > self.max_token_len + 1:
            return []
        found: set[str] = set()
        for key in _deletion_keys(word):
            found.update(self.deletions.get(key, ()))
        return sorted(found)

    def meaning_of_token(self, token: str) -> Meaning | None:
        return self.phrases.get((token,))


def _deletion_keys(word: str) -> set[str]:
    return {word} | {word[:i] + word[i + 1 :] for i in range(len(word))}


def _plurals(word: str) -> tuple[str, ...]:
    if " " in word or word.endswith("s"):
        return ()
    return (word + ("es" if word.endswith(("x", "sh", "ch")) else "s"),)


def _hedge_forms(value: str) -> set[str]:
    forms = {value + "ish", value + value[-1] + "ish", value + "y"}
    if value.endswith("e"):
        forms |= {value[:-1] + "ish", value[:-1] + "y"}
    return forms


def colour_neighbours(colours: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Per colour, the nearest other colour on each side of the hue circle (within 90 deg)."""
    hues = {c: color_hue_deg(rgb) for c in colours if (rgb := color_rgb(c)) is not None}
    out: dict[str, tuple[str, ...]] = {}
    for c, h in hues.items():
        best: dict[int, tuple[float, str]] = {}
        for o, g in hues.items():
            if o == c:
                continue
            d = (g - h + 180.0) % 360.0 - 180.0
            side = 1 if d > 0 else -1
            if abs(d) <= HEDGE_NEIGHBOUR_MAX_DEG and (side not in best or abs(d) < best[side][0]):
                best[side] = (abs(d), o)
        out[c] = tuple(o for _, o in sorted(best.values()))
    return out


def _add(phrases: dict[tuple[str, ...], Meaning], words: str, meaning: Meaning) -> None:
    key = tuple(tokenize(words))
    if not key:
        return
    old = phrases.get(key)
    if old is not None and old.kind == "value" and meaning.kind == "value":
        if old.attribute != meaning.attribute or old.outside != meaning.outside:
            if not old.outside:  # the vocabulary's own meaning wins over a background one
                return
        else:
            merged = tuple(dict.fromkeys((*old.values, *meaning.values)))
            meaning = Meaning("value", old.attribute, merged, old.outside)
    elif old is not None and old.kind != "filler" and meaning.kind == "filler":
        return
    phrases[key] = meaning


_CACHE: dict[tuple[int, int], tuple[Vocabulary, Vocabulary | None, Lexicon]] = {}


def build_lexicon(vocabulary: Vocabulary, background: Vocabulary | None) -> Lexicon:
    """The lexicon of `vocabulary`, with `background` words outside it (cached per object)."""
    key = (id(vocabulary), id(background))
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is vocabulary and hit[1] is background:
        return hit[2]
    lex = _build(vocabulary, background)
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[key] = (vocabulary, background, lex)
    return lex


def _build(vocabulary: Vocabulary, background: Vocabulary | None) -> Lexicon:
    phrases: dict[tuple[str, ...], Meaning] = {}
    for w in FILLER:
        _add(phrases, w, Meaning("filler"))
    for w in _NOT_WORDS:
        phrases[(w,)] = Meaning("not")
    for p in _NOT_PHRASES:
        phrases[p] = Meaning("not")
    for w in _OR_WORDS:
        phrases[(w,)] = Meaning("or")
    for w in _AND_WORDS:
        phrases[(w,)] = Meaning("and")
    for w in _HEDGE_WORDS:
        phrases[(w,)] = Meaning("hedge")
    for p in _HEDGE_PHRASES:
        phrases[p] = Meaning("hedge")
    phrases[("ish",)] = Meaning("postfix_hedge")
    own = {f.name for f in vocabulary}
    sources = [(vocabulary, False)]
    if background is not None:
        sources.append((background, True))
    for vocab, outside in sources:
        for fam in vocab:
            if fam.name not in own:
                continue
            mine = set(vocabulary[fam.name].values)
            for v in fam.values:
                # a value both share keeps the built-in words too (a file adds synonyms)
                out = outside and v not in mine
                words = (v, *fam.words(v))
                for w in words:
                    for form in (w, *(_plurals(w) if fam.name == "shape" else ())):
                        _add(phrases, form, Meaning("value", fam.name, (v,), out))
                if fam.name == "color":
                    for form in _hedge_forms(v):
                        if tuple(tokenize(form)) not in phrases:
                            phrases[tuple(tokenize(form))] = Meaning("hedged", "color", (v,), out)
    by_first: dict[str, list[tuple[str, ...]]] = {}
    for key in phrases:
        by_first.setdefault(key[0], []).append(key)
    content = sorted(
        {" ".join(k) for k, m in phrases.items() if m.kind == "value" and not m.outside}
    )
    colours = vocabulary["color"].values if "color" in own else ()
    tokens = frozenset(t for k in phrases for t in k)
    deletions: dict[str, list[str]] = {}
    for t in sorted(tokens):
        for d in _deletion_keys(t):
            deletions.setdefault(d, []).append(t)
    return Lexicon(
        phrases,
        {t: tuple(sorted(ks, key=len, reverse=True)) for t, ks in by_first.items()},
        tokens,
        tuple(content),
        colour_neighbours(tuple(colours)),
        {d: tuple(ts) for d, ts in deletions.items()},
        max((len(t) for t in tokens), default=0),
    )
