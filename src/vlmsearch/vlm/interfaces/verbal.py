"""Verbalized confidence: Top-1 (an answer and its confidence) and Top-k (k guesses)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.errors import AllZeroError, InvalidScoreError, SchemaError
from vlmsearch.vlm.interfaces.base import (
    INTERFACES,
    ElicitationInterface,
    attribute_block,
    object_schema,
)
from vlmsearch.vlm.interfaces.parsing import answer_number, as_confidence, value_index

__all__ = ["VerbalTop1", "VerbalTopK"]


@INTERFACES.register("verbal-top1")
@dataclass(frozen=True)
class VerbalTop1(ElicitationInterface):
    """Verbalized-Top-1: answer a with confidence c; q(a) = c, every other value (1 - c) / (K - 1).

    A confidence in (1, 100] is read as a percentage; above 100, negative or not
    finite raises `InvalidScoreError`.
    """

    name: ClassVar[str] = "verbal-top1"

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        example = ", ".join(
            f'"{a.name}": {{"answer": "<one of its values>", "confidence": <probability>}}'
            for a in attributes[:1]
        )
        return (
            "For each attribute below, give your best guess of the value that describes the "
            "object in the image, and your confidence that the guess is correct as a "
            "probability between 0 and 1.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            "Answer with a JSON object that maps each attribute to an object with keys "
            f'"answer" and "confidence", like {{{example}, ...}}.'
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        return object_schema(
            {
                a.name: object_schema(
                    {
                        "answer": {"type": "string", "enum": list(a.values)},
                        "confidence": {"type": "number", "description": "probability 0-1"},
                    }
                )
                for a in attributes
            }
        )

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        if not isinstance(entry, dict) or "answer" not in entry or "confidence" not in entry:
            raise SchemaError(f"{attr.name}: expected {{'answer': ..., 'confidence': ...}}", raw)
        i = value_index(attr, entry["answer"], raw)
        c = as_confidence(entry["confidence"], f"{attr.name}.confidence", raw)
        k = len(attr.values)
        q = np.full(k, (1.0 - c) / (k - 1))
        q[i] = c
        return q


@INTERFACES.register("verbal-topk")
@dataclass(frozen=True)
class VerbalTopK(ElicitationInterface):
    """Verbalized-Top-k (k=3): k guesses with probabilities; the leftover mass is spread evenly.

    Listed values get their stated probability; 1 - (listed sum) is shared equally
    by the unlisted values; if the listed sum exceeds 1 (or every value is listed)
    the listed probabilities are renormalized and unlisted values get 0. Fewer
    than k guesses are accepted; more than K, a repeated value, or an empty list
    raise `SchemaError`. If any probability is above 1 and all are at most 100
    they are read as percentages.
    """

    name: ClassVar[str] = "verbal-topk"
    k: int = 3

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError("verbal-topk needs k >= 1")

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        one = '{"value": "<one of its values>", "probability": <probability>}'
        return (
            f"For each attribute below, give your {self.k} most likely guesses of the value that "
            "describes the object in the image, each with the probability that it is correct. "
            "List the most likely guess first; the probabilities of one attribute must not sum "
            "to more than 1.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            f"Answer with a JSON object that maps each attribute to a list of {self.k} objects "
            f'like {one}, e.g. {{"{attributes[0].name}": [{one}, ...], ...}}.'
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        item = {
            "value": {"type": "string"},
            "probability": {"type": "number", "description": "probability 0-1"},
        }
        props = {}
        for a in attributes:
            it = object_schema(dict(item))
            it["properties"] = {**item, "value": {"type": "string", "enum": list(a.values)}}
            props[a.name] = {
                "type": "array",
                "items": it,
                "description": f"the {min(self.k, len(a.values))} most likely values",
            }
        return object_schema(props)

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        k_all = len(attr.values)
        if not isinstance(entry, list) or not entry:
            raise SchemaError(f"{attr.name}: expected a non-empty list of guesses", raw)
        if len(entry) > k_all:
            raise SchemaError(f"{attr.name}: {len(entry)} guesses for {k_all} values", raw)
        idx: list[int] = []
        probs: list[float] = []
        for g in entry:
            if not isinstance(g, dict) or "value" not in g or "probability" not in g:
                raise SchemaError(f"{attr.name}: a guess must be {{'value', 'probability'}}", raw)
            i = value_index(attr, g["value"], raw)
            if i in idx:
                raise SchemaError(f"{attr.name}: {attr.values[i]!r} is guessed twice", raw)
            idx.append(i)
            probs.append(answer_number(g["probability"], f"{attr.name}.{attr.values[i]}", raw))
        p = np.asarray(probs)
        if np.any(p > 1.0):
            if np.all(p <= 100.0):
                p = p / 100.0
            else:
                raise InvalidScoreError(f"{attr.name}: {p.max():g} is not a probability", raw)
        q = np.zeros(k_all)
        q[idx] = p
        listed = float(p.sum())
        unlisted = k_all - len(idx)
        if listed > 1.0 or unlisted == 0:
            if listed <= 0.0:
                raise AllZeroError(f"{attr.name}: every probability is zero", raw)
            return q / listed
        mask = np.ones(k_all, dtype=bool)
        mask[idx] = False
        q[mask] = (1.0 - listed) / unlisted
        return q
