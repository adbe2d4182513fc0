"""Attribute families and vocabularies: ordered categorical value sets, with synonyms.

A `Vocabulary` is data: an ordered tuple of `AttributeFamily` (name, values, and the words
a description may use for each value). The order fixes array layouts everywhere. The
built-in vocabularies and user ones are TOML files (`world.vocabulary_file`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

from vlmsearch.errors import DescriptionError

__all__ = ["MAX_FAMILIES", "MAX_VALUES"]

#: The most attribute families a vocabulary may have. Eight covers any description a
#: person writes about one object (colour, shape, pattern, size, outline, material, ...);
#: every family adds a question to each VLM query and a factor to the identity likelihood.
MAX_FAMILIES = 8
#: The most values one family may have: the semantic gain tables grow with K per family
#: (`planning.semantic_gain`), and 16 is past any colour list the embedded VLM tells apart.
MAX_VALUES = 16


@dataclass(frozen=True)
class AttributeFamily:
    """One categorical attribute: a name and its ordered value set V_a."""

    name: str
    values: tuple[str, ...]
    #: Words a description may use for a value besides its name, as (value, words) pairs; a
    #: word listed under several values means any of them ("four-sided": square or diamond).
    synonyms: tuple[tuple[str, tuple[str, ...]], ...] = field(default=(), compare=False)
    #: Reference sRGB per value (colour families of vocabulary files), as (value, rgb) pairs.
    rgb: tuple[tuple[str, tuple[int, int, int]], ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        if len(self.values) < 2:
            raise DescriptionError(f"attribute {self.name!r} needs at least two values")
        if len(set(self.values)) != len(self.values):
            raise DescriptionError(f"attribute {self.name!r} has repeated values")
        if len(self.values) > MAX_VALUES:
            raise DescriptionError(
                f"attribute {self.name!r} has {len(self.values)} values; at most {MAX_VALUES}"
            )

    @property
    def k(self) -> int:
        """Number of values K = |V_a|."""
        return len(self.values)

    def words(self, value: str) -> tuple[str, ...]:
        """The synonyms a description may use for `value` (its own name not included)."""
        return dict(self.synonyms).get(value, ())

    def index(self, value: str) -> int:
        try:
            return self.values.index(value)
        except ValueError:
            raise DescriptionError(
                f"{value!r} is not a {self.name}; known: {', '.join(self.values)}"
            ) from None


@dataclass(frozen=True)
class Vocabulary:
    """Ordered attribute families; the order fixes array layouts everywhere."""

    name: str
    families: tuple[AttributeFamily, ...]
    _word_index: dict[str, str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.families:
            raise DescriptionError(f"vocabulary {self.name!r} has no attribute family")
        if len(self.families) > MAX_FAMILIES:
            raise DescriptionError(
                f"vocabulary {self.name!r} has {len(self.families)} attribute families; "
                f"at most {MAX_FAMILIES}"
            )
        if len({f.name for f in self.families}) != len(self.families):
            raise DescriptionError(f"vocabulary {self.name!r} repeats an attribute family")
        index: dict[str, str] = {}
        for fam in self.families:
            for v in fam.values:
                if v in index:
                    raise DescriptionError(f"word {v!r} belongs to two attribute families")
                index[v] = fam.name
        object.__setattr__(self, "_word_index", index)

    def __iter__(self) -> Iterator[AttributeFamily]:
        return iter(self.families)

    def __getitem__(self, name: str) -> AttributeFamily:
        for fam in self.families:
            if fam.name == name:
                return fam
        raise DescriptionError(
            f"unknown attribute {name!r}; known: {', '.join(self.attribute_names)}"
        )

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.families)

    def family_of(self, word: str) -> str | None:
        """The attribute a value word belongs to, or None."""
        return self._word_index.get(word)

    def describe(self) -> str:
        """Human-readable listing used in error messages."""
        return "; ".join(f"{f.name}: {', '.join(f.values)}" for f in self.families)

    def n_combinations(self) -> int:
        n = 1
        for f in self.families:
            n *= f.k
        return n

    def validate(self, attributes: Mapping[str, str], *, complete: bool = True) -> None:
        """Check that every attribute value is known (and, if `complete`, all are present)."""
        for name, value in attributes.items():
            self[name].index(value)
        if complete:
            missing = [n for n in self.attribute_names if n not in attributes]
            if missing:
                raise DescriptionError(f"missing attributes: {', '.join(missing)}")

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "families": {f.name: list(f.values) for f in self.families}}

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> Vocabulary:
        fams = data["families"]
        assert isinstance(fams, Mapping)
        return cls(
            name=str(data["name"]),
            families=tuple(AttributeFamily(str(k), tuple(v)) for k, v in fams.items()),
        )
