"""Parsing helpers the JSON interfaces share: one answer's JSON object, entries, values, numbers.

Each helper raises the `MalformedAnswerError` subclass that says what is wrong, carrying the
raw answer text (the conventions are listed in `vlmsearch.vlm.interfaces`).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from vlmsearch.vlm.base import AttributeQuery, Choice
from vlmsearch.vlm.errors import (
    InvalidScoreError,
    NotJSONError,
    RefusalError,
    SchemaError,
    TruncatedError,
    UnknownValueError,
)

__all__ = [
    "REFUSAL_RE",
    "answer_number",
    "as_confidence",
    "attribute_entry",
    "load_json_answer",
    "value_index",
    "value_table",
]

#: A text that opens like a refusal ("I'm sorry", "I can't", ...).
REFUSAL_RE = re.compile(
    r"^\s*(i'?m sorry|i am sorry|sorry|i can(no|')?t|i cannot|i am unable|i'?m unable|"
    r"i am not able|i'?m not able|as an ai|unfortunately)",
    re.IGNORECASE,
)
_FENCE_RE = re.compile(r"^\s*```[a-zA-Z0-9_-]*\s*\n?(.*?)\n?\s*```\s*$", re.DOTALL)


def _check_finish(choice: Choice) -> None:
    if choice.finish_reason in ("refusal", "content_filter"):
        raise RefusalError(f"the model refused ({choice.finish_reason})", choice.text)
    if choice.finish_reason == "length":
        raise TruncatedError("the answer was cut off (finish_reason 'length')", choice.text)


def _cut_off(text: str) -> bool:
    """True when JSON text ends inside a string or with brackets still open."""
    depth, in_string, escaped = 0, False, False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "{[":
            depth += 1
        elif ch in "}]":
            depth -= 1
    return in_string or depth > 0


def load_json_answer(choice: Choice) -> dict[str, Any]:
    """The JSON object of one answer, or the typed error saying why there is none."""
    _check_finish(choice)
    raw = choice.text
    text = raw.strip()
    if not text:
        raise RefusalError("empty answer", raw)
    fence = _FENCE_RE.match(text)
    if fence:
        text = fence.group(1).strip()
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:  # also a 5000-digit number, deep nesting
        start, end = text.find("{"), text.rfind("}")
        data = None
        if 0 < start < end:  # prose around one JSON object
            try:
                data = json.loads(text[start : end + 1])
            except (ValueError, RecursionError):
                data = None
        if data is None:
            if REFUSAL_RE.match(text):
                raise RefusalError("the model refused", raw) from None
            if text[0] in "{[" and _cut_off(text):
                raise TruncatedError("the JSON answer stops mid-way", raw) from None
            why = getattr(exc, "msg", None) or type(exc).__name__
            raise NotJSONError(f"the answer is not JSON ({why})", raw) from None
    if not isinstance(data, dict):
        raise SchemaError(f"expected a JSON object, got {type(data).__name__}", raw)
    if data.get("refusal"):
        raise RefusalError("the answer carries a refusal", raw)
    return data


def attribute_entry(data: Mapping[str, Any], attr: AttributeQuery, raw: str) -> Any:
    """The answer's entry for `attr` (its name matched case-insensitively after trimming)."""
    if attr.name in data:
        return data[attr.name]
    folded = {str(k).strip().lower(): v for k, v in data.items()}
    key = attr.name.strip().lower()
    if key not in folded:
        raise SchemaError(f"the answer has no entry for attribute {attr.name!r}", raw)
    return folded[key]


def value_index(attr: AttributeQuery, name: Any, raw: str) -> int:
    """The index in V_a of a value name (matched case-insensitively after trimming)."""
    if not isinstance(name, str):
        raise SchemaError(f"{attr.name}: expected a value name, got {name!r}", raw)
    key = name.strip().lower()
    for i, v in enumerate(attr.values):
        if v.lower() == key:
            return i
    raise UnknownValueError(f"{attr.name}: {name!r} is not one of {', '.join(attr.values)}", raw)


def answer_number(x: Any, what: str, raw: str) -> float:
    """A JSON number that is finite and nonnegative, as a float."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise SchemaError(f"{what}: expected a number, got {x!r}", raw)
    v = float(x)
    if not math.isfinite(v):
        raise InvalidScoreError(f"{what}: {x!r} is not finite", raw)
    if v < 0.0:
        raise InvalidScoreError(f"{what}: {x!r} is negative", raw)
    return v


def value_table(entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
    """A {value: number} object covering exactly V_a, as an array in V_a's order."""
    if not isinstance(entry, dict):
        raise SchemaError(f"{attr.name}: expected an object of value -> number", raw)
    out = np.full(len(attr.values), np.nan)
    for key, x in entry.items():
        i = value_index(attr, key, raw)
        if not math.isnan(out[i]):
            raise SchemaError(f"{attr.name}: value {attr.values[i]!r} appears twice", raw)
        out[i] = answer_number(x, f"{attr.name}.{key}", raw)
    missing = [v for v, x in zip(attr.values, out, strict=True) if math.isnan(x)]
    if missing:
        raise SchemaError(f"{attr.name}: no number for {', '.join(missing)}", raw)
    return out


def as_confidence(x: Any, what: str, raw: str) -> float:
    """A probability in [0, 1]; 1 < x <= 100 is read as a percentage (chat models do that)."""
    v = answer_number(x, what, raw)
    if v > 1.0:
        if v <= 100.0:
            return v / 100.0
        raise InvalidScoreError(f"{what}: {x!r} is not a probability", raw)
    return v
