"""Verbalized confidence: Top-1 (an answer and its confidence) and Top-k (k guesses)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.errors import AllZeroError, InvalidScoreError, SchemaError
from vlmsearch.vlm.interfaces.base import (
    INTERFACES,
    ElicitationInterface,
    Question,
    attribute_block,
    attributes_from_prompt,
    object_schema,
)
from vlmsearch.vlm.interfaces.parsing import as_confidence, number, value_index

if TYPE_CHECKING:  # pragma: no cover - typing only
    from vlmsearch.vlm.embedded.answers import AnswerWriter

__all__ = ["VerbalTop1", "VerbalTopK"]


@INTERFACES.register("verbal-top1")
@dataclass(frozen=True)
class VerbalTop1(ElicitationInterface):
    """Verbalized-Top-1: answer a with confidence c; q(a) = c, every other value (1 - c) / (K - 1).

    A confidence in (1, 100] is read as a percentage; above 100, negative or not
    finite raises `InvalidScoreError`. The embedded VLM answers argmax r with confidence
    max r_dec rounded to 5 % steps and never below 50 %, the coarse, overconfident verbal
    confidence Xiong et al. (ICLR 2024) report.
    """

    name: ClassVar[str] = "verbal-top1"
    format_marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"give your (single )?best guess", re.I
    )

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

    @classmethod
    def values_from_schema(cls, prop: Mapping[str, Any]) -> list[str] | None:
        sub = prop.get("properties")
        if prop.get("type") != "object" or not isinstance(sub, dict):
            return None
        if set(sub) != {"answer", "confidence"}:
            return None
        answer = sub["answer"]
        enum = answer.get("enum", []) if isinstance(answer, dict) else []
        return [str(v) for v in enum] if isinstance(enum, list) else []

    @classmethod
    def embedded_entry(
        cls, attribute: AttributeQuery, r: np.ndarray, question: Question, writer: AnswerWriter
    ) -> Any:
        conf = float(writer.decoded(r).max())
        conf = max(writer.verbal(conf), writer.config.verbal_top1_floor)
        return {"answer": attribute.values[int(np.argmax(r))], "confidence": conf}


@INTERFACES.register("verbal-topk")
@dataclass(frozen=True)
class VerbalTopK(ElicitationInterface):
    """Verbalized-Top-k (k=3): k guesses with probabilities; the leftover mass is spread evenly.

    Listed values get their stated probability; 1 - (listed sum) is shared equally
    by the unlisted values; if the listed sum exceeds 1 (or every value is listed)
    the listed probabilities are renormalized and unlisted values get 0. Fewer
    than k guesses are accepted; more than K, a repeated value, or an empty list
    raise `SchemaError`. If any probability is above 1 and all are at most 100
    they are read as percentages. The embedded VLM lists the k most likely values of r
    with probabilities rounded to 5 % steps, at least 5 % each, the first lowered so the
    listed sum stays <= 1 (better calibrated than Top-1, as Tian et al., EMNLP 2023, found).
    """

    name: ClassVar[str] = "verbal-topk"
    format_marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"give your (\d+) most likely guesses", re.I
    )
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
            probs.append(number(g["probability"], f"{attr.name}.{attr.values[i]}", raw))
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

    # -- the embedded VLM ----------------------------------------------------------------------

    @classmethod
    def question_from_prompt(
        cls,
        prompt: str,
        match: re.Match[str],
        schema_attributes: tuple[AttributeQuery, ...],
    ) -> Question | None:
        """The default reading, with k from "give your <k> most likely guesses"."""
        attrs = attributes_from_prompt(prompt) or schema_attributes
        return Question(cls.name, attrs, k=max(1, int(match.group(1)))) if attrs else None

    @classmethod
    def values_from_schema(cls, prop: Mapping[str, Any]) -> list[str] | None:
        items = prop.get("items")
        if prop.get("type") != "array" or not isinstance(items, dict):
            return None
        item_props = items.get("properties", {})
        value = item_props.get("value", {}) if isinstance(item_props, dict) else {}
        enum = value.get("enum", []) if isinstance(value, dict) else []
        return [str(v) for v in enum] if isinstance(enum, list) else []

    @classmethod
    def embedded_entry(
        cls, attribute: AttributeQuery, r: np.ndarray, question: Question, writer: AnswerWriter
    ) -> Any:
        order = np.argsort(-r, kind="stable")[: min(question.k, len(attribute.values))]
        step = writer.config.verbal_step
        probs = [max(writer.verbal(float(r[i])), step) for i in order]
        probs[0] = min(probs[0], round(1.0 - sum(probs[1:]), 2))  # listed sum <= 1
        return [
            {"value": attribute.values[int(i)], "probability": pr}
            for i, pr in zip(order, probs, strict=True)
        ]
