"""Reading a request: which registered interface asks, about which attributes and values.

The embedded VLM reads only the words of a request, as an OpenAI-compatible server receives
them, never `VLMRequest.interface` or `.attributes`. Every interface registered in
`INTERFACES` says how to recognise its own requests: the first `format_marker` found in the
system and user text names the format, and that interface reads the rest
(`question_from_prompt`); a request whose text names no format is read from its JSON schema,
as the one interface whose answer shape every attribute entry has (`values_from_schema`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.interfaces import INTERFACES, ElicitationInterface, Question

__all__ = ["Question", "answering_interfaces", "read_question", "recognise"]

Interface = type[ElicitationInterface]


def answering_interfaces() -> list[Interface]:
    """The registered interface classes (by name) the embedded VLM can recognise."""
    return [
        cls
        for cls in INTERFACES.values()
        if isinstance(cls, type) and issubclass(cls, ElicitationInterface)
    ]


def _from_schema(
    schema: Mapping[str, Any], interfaces: Iterable[Interface]
) -> tuple[Interface, Question] | None:
    """The one interface whose answer shape every property of `schema` has, and its question."""
    props = schema.get("properties")
    if not isinstance(props, dict) or not props:
        return None
    if not all(isinstance(sub, dict) for sub in props.values()):
        return None
    found = []
    for cls in interfaces:
        attrs = []
        for name, sub in props.items():
            values = cls.values_from_schema(sub)
            if values is None or len(values) < 2:
                break
            attrs.append(AttributeQuery(str(name), tuple(values)))
        else:
            found.append((cls, Question(cls.name, tuple(attrs))))
    return found[0] if len(found) == 1 else None


def recognise(
    prompt: str,
    system_prompt: str = "",
    json_schema: Mapping[str, Any] | None = None,
    interfaces: Iterable[Interface] | None = None,
) -> tuple[Interface, Question] | None:
    """The interface that asks and what it asks, or None if the words are unclear.

    `interfaces` defaults to every registered one (`answering_interfaces`). The marker found
    earliest in ``system_prompt + "\\n" + prompt`` wins (on a tie, the first interface by
    name); without a marker the JSON schema decides.
    """
    itfs = answering_interfaces() if interfaces is None else list(interfaces)
    text = f"{system_prompt}\n{prompt}"
    best: tuple[Interface, re.Match[str]] | None = None
    for cls in itfs:
        m = cls.format_marker.search(text) if cls.format_marker is not None else None
        if m is not None and (best is None or m.start() < best[1].start()):
            best = (cls, m)
    by_schema = _from_schema(json_schema, itfs) if isinstance(json_schema, Mapping) else None
    if best is None:
        return by_schema
    cls, match = best
    question = cls.question_from_prompt(
        prompt, match, by_schema[1].attributes if by_schema is not None else ()
    )
    return None if question is None else (cls, question)


def read_question(
    prompt: str, system_prompt: str = "", json_schema: Mapping[str, Any] | None = None
) -> Question | None:
    """Recover format and attributes from the words of a request, or None if they are unclear.

    The format comes from the registered interfaces' prompt wording (`recognise`);
    attributes from lines "- name: v1, v2, ..."; Token-Logprob from "What is the <attribute>
    of the object" and option lines "A. value". If the prompt names no format or no
    attributes, the JSON schema's structure is used instead.
    """
    found = recognise(prompt, system_prompt, json_schema)
    return None if found is None else found[1]
