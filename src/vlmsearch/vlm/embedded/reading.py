"""Reading a request: which interface asks, about which attributes and values.

The embedded VLM reads only the words of a request, as an OpenAI-compatible server receives
them, never `VLMRequest.interface` or `.attributes`. Every answer writer registered in
`writers.ANSWER_WRITERS` says how to recognise its interface's requests: the first `marker`
found in the system and user text names the format, and that writer reads the rest
(`AnswerWriter.read`); a request whose text names no format is read from its JSON schema,
as the one interface whose answer shape every attribute entry has (`values_from_schema`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.embedded.writers import ANSWER_WRITERS, AnswerWriter, Question

__all__ = [
    "answer_writers",
    "recognise",
]


def answer_writers() -> list[AnswerWriter]:
    """One writer of every registered interface name, by name (the reader's tie order).

    An entry point that is not an `AnswerWriter` class is left out, as if not registered.
    """
    return [
        cls(name)
        for name, cls in ANSWER_WRITERS.items()
        if isinstance(cls, type) and issubclass(cls, AnswerWriter)
    ]


def _from_schema(
    schema: Mapping[str, Any], writers: Iterable[AnswerWriter]
) -> tuple[AnswerWriter, Question] | None:
    """The one writer whose answer shape every property of `schema` has, and its question."""
    props = schema.get("properties")
    if not isinstance(props, dict) or not props:
        return None
    if not all(isinstance(sub, dict) for sub in props.values()):
        return None
    found = []
    for w in writers:
        attrs = []
        for name, sub in props.items():
            values = w.values_from_schema(sub)
            if values is None or len(values) < 2:
                break
            attrs.append(AttributeQuery(str(name), tuple(values)))
        else:
            found.append((w, Question(w.interface, tuple(attrs))))
    return found[0] if len(found) == 1 else None


def recognise(
    prompt: str,
    system_prompt: str = "",
    json_schema: Mapping[str, Any] | None = None,
    writers: Iterable[AnswerWriter] | None = None,
) -> tuple[AnswerWriter, Question] | None:
    """The writer of the interface that asks and what it asks, or None if the words are unclear.

    `writers` defaults to every registered one (`answer_writers`). The marker found earliest
    in ``system_prompt + "\\n" + prompt`` wins (on a tie, the first interface by name);
    without a marker the JSON schema decides.
    """
    ws = answer_writers() if writers is None else list(writers)
    text = f"{system_prompt}\n{prompt}"
    best: tuple[AnswerWriter, re.Match[str]] | None = None
    for w in ws:
        m = w.marker.search(text) if w.marker is not None else None
        if m is not None and (best is None or m.start() < best[1].start()):
            best = (w, m)
    by_schema = _from_schema(json_schema, ws) if isinstance(json_schema, Mapping) else None
    if best is None:
        return by_schema
    w, match = best
    question = w.read(prompt, match, by_schema[1].attributes if by_schema is not None else ())
    return None if question is None else (w, question)


def read_question(
    prompt: str, system_prompt: str = "", json_schema: Mapping[str, Any] | None = None
) -> Question | None:
    """Recover format and attributes from the words of a request, or None if they are unclear.

    The format comes from the registered writers' markers (`recognise`); attributes from
    lines "- name: v1, v2, ..."; Token-Logprob from "What is the <attribute> of the object"
    and option lines "A. value". If the prompt names no format or no attributes, the JSON
    schema's structure is used instead.
    """
    found = recognise(prompt, system_prompt, json_schema)
    return None if found is None else found[1]
