"""Target descriptions: per described attribute, the acceptable values and their weights.

A `Description` D gives, per mentioned attribute a (the described set A_D, paper §III-C),
weights D_a(v) in [0, 1] over the vocabulary's values: how acceptable value v is (the best
value has weight 1; 0 is excluded). "red striped triangle" is *crisp* (one value of weight
1 per attribute); "red or orange" (both 1), "not blue" (every other value 1) and
"reddish" (red 1, its hue neighbours `HEDGE_WEIGHT`) are not. Attributes it does not
mention are free. Eq. 9 over such a description is `belief.identity.description_compatibility`.
The vocabularies themselves are TOML files (`world.vocabulary_file`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from vlmsearch.errors import DescriptionError
from vlmsearch.world.vocabulary import AttributeFamily, Vocabulary
from vlmsearch.world.vocabulary_file import (
    BUILTIN_VOCABULARIES,
    builtin_vocabulary,
    load_vocabulary_file,
)

__all__ = [
    "Target",
]

#: One described attribute's desired value(s) for the maths: the value's index in V_a
#: (crisp), or the weights D_a(v) over all of V_a.
Target = int | tuple[float, ...]
#: One described attribute in a `Description`: a value word (crisp) or (value, weight) pairs.
Wanted = str | tuple[tuple[str, float], ...]

DEFAULT_VOCABULARY = builtin_vocabulary("default")
#: The paper's 3x3x3 vocabulary: the first three values of each default family.
PAPER_VOCABULARY = builtin_vocabulary("paper")

#: The vocabulary files shipped in the package (`vocabulary_file.BUILTIN_VOCABULARIES`).
_VOCABULARIES = {
    "default": DEFAULT_VOCABULARY,
    "paper": PAPER_VOCABULARY,
    **{n: builtin_vocabulary(n) for n in BUILTIN_VOCABULARIES if n not in ("default", "paper")},
}


@lru_cache(maxsize=32)
def _file_vocabulary(path: str, mtime: float) -> Vocabulary:
    return load_vocabulary_file(path)


def get_vocabulary(name: str) -> Vocabulary:
    """A named vocabulary (`default`, `paper`, `paper4`, `paper5`, `3d`) or a vocabulary file
    (.toml)."""
    if name in _VOCABULARIES:
        return _VOCABULARIES[name]
    if name.endswith(".toml"):
        p = Path(name)
        try:
            mtime = p.stat().st_mtime
        except OSError:
            raise DescriptionError(f"vocabulary file {name!r} does not exist") from None
        return _file_vocabulary(name, mtime)
    raise DescriptionError(
        f"unknown vocabulary {name!r}; known: {', '.join(_VOCABULARIES)} (or a .toml file)"
    )


def _canonical(
    fam: AttributeFamily, wanted: str | Mapping[str, float] | tuple[tuple[str, float], ...]
) -> Wanted:
    """A checked entry: a word (crisp) or (value, weight) pairs, scaled to max 1, zeros dropped."""
    if isinstance(wanted, str):
        fam.index(wanted)
        return wanted
    pairs = dict(wanted)
    for v, w in pairs.items():
        fam.index(v)
        if not (0.0 <= float(w) <= 1.0):
            raise DescriptionError(f"weight of {fam.name} {v!r} must be in [0, 1], got {w}")
    top = max((float(w) for w in pairs.values()), default=0.0)
    if top <= 0.0:
        raise DescriptionError(f"no {fam.name} is acceptable: every weight is 0")
    kept = tuple((v, float(pairs[v]) / top) for v in fam.values if float(pairs.get(v, 0.0)) > 0)
    if len(kept) == 1:
        return kept[0][0]
    return kept


@dataclass(frozen=True)
class Description:
    """A (possibly partial) target description: attribute -> desired value d_a or weights D_a.

    `attributes` pairs each described attribute (vocabulary order) with a value word (crisp)
    or with (value, weight) pairs over its acceptable values (weights in (0, 1], max 1).
    """

    attributes: tuple[tuple[str, Wanted], ...]

    @classmethod
    def from_mapping(
        cls,
        mapping: Mapping[str, str | Mapping[str, float] | tuple[tuple[str, float], ...]],
        vocabulary: Vocabulary,
    ) -> Description:
        """From attribute -> value word, or attribute -> {value: weight} (checked, canonical)."""
        if not mapping:
            raise DescriptionError("a description must name at least one attribute value")
        order = vocabulary.attribute_names
        entries = {a: _canonical(vocabulary[a], w) for a, w in mapping.items()}
        return cls(tuple(sorted(entries.items(), key=lambda kv: order.index(kv[0]))))

    @property
    def is_crisp(self) -> bool:
        """True when every described attribute has exactly one acceptable value."""
        return all(isinstance(w, str) for _, w in self.attributes)

    def as_dict(self) -> dict[str, str]:
        """attribute -> value of a crisp description (`DescriptionError` for a weighted one)."""
        if not self.is_crisp:
            raise DescriptionError(
                f"description {self.text()!r} has weighted values; read weights() instead"
            )
        return {a: str(w) for a, w in self.attributes}

    def weights(self) -> dict[str, dict[str, float]]:
        """attribute -> {value: D_a(value)} over the acceptable values (crisp: weight 1)."""
        return {a: ({w: 1.0} if isinstance(w, str) else dict(w)) for a, w in self.attributes}

    def weight(self, attribute: str, value: str) -> float:
        """D_a(value): 0 for an excluded value, 1 for a free attribute."""
        for a, w in self.attributes:
            if a == attribute:
                return (
                    (1.0 if w == value else 0.0) if isinstance(w, str) else dict(w).get(value, 0.0)
                )
        return 1.0

    def targets(self, vocabulary: Vocabulary) -> tuple[Target, ...]:
        """Per described attribute (vocabulary order): index of d_a if crisp, else D_a over V_a."""
        out: list[Target] = []
        for a, w in self.attributes:
            fam = vocabulary[a]
            if isinstance(w, str):
                out.append(fam.index(w))
            else:
                d = dict(w)
                out.append(tuple(float(d.get(v, 0.0)) for v in fam.values))
        return tuple(out)

    @property
    def described(self) -> tuple[str, ...]:
        """The described attribute names A_D, in vocabulary order."""
        return tuple(a for a, _ in self.attributes)

    def matches(self, attributes: Mapping[str, str]) -> bool:
        """True when a full attribute assignment has an acceptable value of every described one."""
        return all(self.weight(a, attributes.get(a, "")) > 0.0 for a, _ in self.attributes)

    def text(self, vocabulary: Vocabulary | None = None) -> str:
        """Canonical phrase: other families first, then colour, pattern, shape (the noun).

        "red striped triangle", "small black-rimmed red striped triangle" (English puts size
        and the like before colour, the shape noun last). A weighted attribute reads "red or
        orange"; values of weight below 1 carry it in brackets ("red or orange (0.25)"), and
        attributes are then separated by commas.
        """
        d = dict(self.attributes)
        natural = ("color", "pattern", "shape")
        order = [a for a, _ in self.attributes if a not in natural] + [a for a in natural if a in d]
        return (" " if self.is_crisp else ", ").join(_phrase(d[a]) for a in order)

    def __str__(self) -> str:
        return self.text()


def _phrase(w: Wanted) -> str:
    if isinstance(w, str):
        return w
    return " or ".join(v if x == 1.0 else f"{v} ({x:.2g})" for v, x in w)


def parse_description(text: str, vocabulary: Vocabulary, *, lenient: bool = False) -> Description:
    """Parse a free-form description with the embedded parser (`world.parser.parse`).

    "red striped triangle", "the crimson stripy three-sided thing", "a red triangle that is
    not striped", "red or orange, with dots". Bad input raises `DescriptionError`; with
    `lenient` unknown words are dropped (`world.parser.parse` returns the warnings).
    """
    from vlmsearch.world.parser import parse

    return parse(text, vocabulary, lenient=lenient).description
