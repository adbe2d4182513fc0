"""The embedded VLM's answer writers for the paper's six interfaces (package docstring,
"Answers": each format's quirks); registered in `writers.ANSWER_WRITERS` on import."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from vlmsearch.vlm.base import AttributeQuery, Choice
from vlmsearch.vlm.embedded.answers import AnswerContext
from vlmsearch.vlm.embedded.writers import (
    AnswerWriter,
    JSONAnswerWriter,
    Question,
    attributes_from_prompt,
    register_answer_writer,
)

__all__ = [
    "DirectProbabilityWriter",
    "DirectScoreWriter",
    "SamplingWriter",
    "TokenLogprobWriter",
    "VerbalTop1Writer",
    "VerbalTopKWriter",
]

_OPTION_LINE = re.compile(r"^[ \t]*([A-Z])[.)][ \t]+(.+?)[ \t]*$", re.M)
_ASKED_ATTRIBUTE = re.compile(r"what is the (.+?) of the object", re.I)


def _table_types(prop: Mapping[str, Any]) -> tuple[list[str], set[Any]] | None:
    """(value names, JSON types of their entries) of a per-value table entry, else None.

    Verbalized-Top-1's {"answer", "confidence"} object is not a table.
    """
    sub = prop.get("properties")
    if prop.get("type") != "object" or not isinstance(sub, dict):
        return None
    if set(sub) == {"answer", "confidence"}:
        return None
    return [str(v) for v in sub], {p.get("type") for p in sub.values() if isinstance(p, dict)}


@register_answer_writer("direct-score")
class DirectScoreWriter(JSONAnswerWriter):
    """Direct-Score: round(10 * r_v / max r), a 0-10 scale relative to the best value."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(r"integer score from 0", re.I)

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        table = _table_types(prop)
        return table[0] if table is not None and table[1] == {"integer"} else None

    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        top = float(r.max())
        return {v: round(10.0 * float(x) / top) for v, x in zip(attribute.values, r, strict=True)}


@register_answer_writer("direct-probability")
class DirectProbabilityWriter(JSONAnswerWriter):
    """Direct-Probability: r rounded to 2 decimals (the sum may be 0.99 or 1.01)."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"estimate the probability that each possible value", re.I
    )

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        # any table that is not all integers (Direct-Score's) reads as probabilities
        table = _table_types(prop)
        return table[0] if table is not None and table[1] != {"integer"} else None

    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        return {v: round(float(x), 2) for v, x in zip(attribute.values, r, strict=True)}


@register_answer_writer("token-logprob")
class TokenLogprobWriter(AnswerWriter):
    """Token-Logprob: one letter token with `top_logprobs` (`AnswerContext.letter_choices`)."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"answer with the letter of the correct option", re.I
    )

    def read(
        self,
        prompt: str,
        match: re.Match[str],
        schema_attributes: tuple[AttributeQuery, ...],
    ) -> Question | None:
        """The asked attribute ("What is the <attribute> of the object") and option lines
        "A. value" (at least two, distinct labels); the JSON schema is not consulted."""
        options = _OPTION_LINE.findall(prompt)
        asked = _ASKED_ATTRIBUTE.search(prompt)
        labels = tuple(lab for lab, _ in options)
        if len(options) < 2 or len(set(labels)) != len(labels):
            return None
        attr = AttributeQuery(
            asked.group(1).strip() if asked else "attribute", tuple(v for _, v in options)
        )
        return Question(self.interface, (attr,), labels=labels)

    def write(
        self, question: Question, readings: Mapping[str, np.ndarray], ctx: AnswerContext
    ) -> list[Choice]:
        return ctx.letter_choices(question.labels, readings[question.attributes[0].name])


@register_answer_writer("sampling")
class SamplingWriter(AnswerWriter):
    """Sampling: each attribute of each of the n choices drawn from r_dec^(1/T)."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"choose exactly one value per attribute", re.I
    )

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        if prop.get("type") == "string" and isinstance(prop.get("enum"), list):
            return [str(v) for v in prop["enum"]]
        return None

    def write(
        self, question: Question, readings: Mapping[str, np.ndarray], ctx: AnswerContext
    ) -> list[Choice]:
        attrs = question.attributes
        draws = {a.name: ctx.sample(ctx.decoded(readings[a.name])) for a in attrs}
        return [
            Choice(json.dumps({a.name: a.values[int(draws[a.name][i])] for a in attrs}))
            for i in range(ctx.n)
        ]


@register_answer_writer("verbal-top1")
class VerbalTop1Writer(JSONAnswerWriter):
    """Verbalized-Top-1: argmax r, confidence max r_dec in 5 % steps and at least 50 %."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(r"give your (single )?best guess", re.I)

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        sub = prop.get("properties")
        if prop.get("type") != "object" or not isinstance(sub, dict):
            return None
        if set(sub) != {"answer", "confidence"}:
            return None
        answer = sub["answer"]
        enum = answer.get("enum", []) if isinstance(answer, dict) else []
        return [str(v) for v in enum] if isinstance(enum, list) else []

    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        conf = float(ctx.decoded(r).max())
        conf = max(ctx.verbal(conf), ctx.config.verbal_top1_floor)
        return {"answer": attribute.values[int(np.argmax(r))], "confidence": conf}


@register_answer_writer("verbal-topk")
class VerbalTopKWriter(JSONAnswerWriter):
    """Verbalized-Top-k: the k most likely values of r, probabilities in 5 % steps (>= 5 %),
    the first lowered so the listed sum stays <= 1."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(
        r"give your (\d+) most likely guesses", re.I
    )

    def read(
        self,
        prompt: str,
        match: re.Match[str],
        schema_attributes: tuple[AttributeQuery, ...],
    ) -> Question | None:
        """The default reading, with k from "give your <k> most likely guesses"."""
        attrs = attributes_from_prompt(prompt) or schema_attributes
        return Question(self.interface, attrs, k=max(1, int(match.group(1)))) if attrs else None

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        items = prop.get("items")
        if prop.get("type") != "array" or not isinstance(items, dict):
            return None
        item_props = items.get("properties", {})
        value = item_props.get("value", {}) if isinstance(item_props, dict) else {}
        enum = value.get("enum", []) if isinstance(value, dict) else []
        return [str(v) for v in enum] if isinstance(enum, list) else []

    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        order = np.argsort(-r, kind="stable")[: min(question.k, len(attribute.values))]
        step = ctx.config.verbal_step
        probs = [max(ctx.verbal(float(r[i])), step) for i in order]
        probs[0] = min(probs[0], round(1.0 - sum(probs[1:]), 2))  # listed sum <= 1
        return [
            {"value": attribute.values[int(i)], "probability": pr}
            for i, pr in zip(order, probs, strict=True)
        ]
