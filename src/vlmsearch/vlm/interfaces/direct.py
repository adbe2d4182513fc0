"""Direct-Score (paper eq. 6) and Direct-Probability: a number per value, normalized."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.errors import (
    PROBABILITY_SUM_TOLERANCE,
    AllZeroError,
    InvalidScoreError,
    ProbabilitySumError,
)
from vlmsearch.vlm.interfaces.base import (
    INTERFACES,
    ElicitationInterface,
    attribute_block,
    object_schema,
)
from vlmsearch.vlm.interfaces.parsing import value_table

__all__: list[str] = []


def _table_example(attributes: Sequence[AttributeQuery], placeholder: str) -> str:
    """The inline JSON example of a per-value table answer (Direct-Score/-Probability)."""
    return ", ".join(
        f'"{a.name}": {{' + ", ".join(f'"{v}": {placeholder}' for v in a.values[:2]) + ", ...}"
        for a in attributes[:2]
    )


def _table_schema(
    attributes: Sequence[AttributeQuery], json_type: str, description: str
) -> dict[str, Any]:
    """JSON schema of a per-value table answer: attribute -> value -> number."""
    return object_schema(
        {
            a.name: object_schema(
                {v: {"type": json_type, "description": description} for v in a.values}
            )
            for a in attributes
        }
    )


@INTERFACES.register("direct-score")
@dataclass(frozen=True)
class DirectScore(ElicitationInterface):
    """Direct-Score (paper eq. 6): an integer score 0-10 per value, normalized: q = s / sum s.

    Any nonnegative finite number is accepted (a 12 still normalizes); all zero
    raises `AllZeroError`.
    """

    name: ClassVar[str] = "direct-score"

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        example = _table_example(attributes, "<0-10>")
        return (
            "For each attribute below, rate how well each possible value describes the object "
            "in the image, with an integer score from 0 (does not match at all) to 10 (matches "
            "perfectly). Score every value independently.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            "Answer with a JSON object that maps each attribute to an object mapping every one "
            f"of its values to its score, like {{{example}}}."
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        return _table_schema(attributes, "integer", "score 0-10")

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        s = value_table(entry, attr, raw)
        total = s.sum()
        if total <= 0.0:
            raise AllZeroError(f"{attr.name}: every score is zero", raw)
        return s / total


@INTERFACES.register("direct-probability")
@dataclass(frozen=True)
class DirectProbability(ElicitationInterface):
    """Direct-Probability: a probability per value, renormalized: q = p / sum p.

    Probabilities above 1 raise `InvalidScoreError`, all zero `AllZeroError`, and a
    sum outside 1 +/- PROBABILITY_SUM_TOLERANCE (0.5) `ProbabilitySumError`.
    """

    name: ClassVar[str] = "direct-probability"

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        example = _table_example(attributes, "<probability>")
        return (
            "For each attribute below, estimate the probability that each possible value is the "
            "correct description of the object in the image. The probabilities of one "
            "attribute's values must sum to 1.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            "Answer with a JSON object that maps each attribute to an object mapping every one "
            f"of its values to a probability between 0 and 1, like {{{example}}}."
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        return _table_schema(attributes, "number", "probability 0-1")

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        p = value_table(entry, attr, raw)
        if np.any(p > 1.0):
            bad = attr.values[int(np.argmax(p))]
            raise InvalidScoreError(f"{attr.name}.{bad}: {p.max():g} is not a probability", raw)
        total = p.sum()
        if total <= 0.0:
            raise AllZeroError(f"{attr.name}: every probability is zero", raw)
        if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
            raise ProbabilitySumError(
                f"{attr.name}: probabilities sum to {total:.3g}, not about 1", raw
            )
        return p / total
