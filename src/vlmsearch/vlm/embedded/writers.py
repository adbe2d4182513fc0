"""How the embedded VLM recognises and answers one interface's requests: its answer writers.

An interface (`vlmsearch.vlm.interfaces`) owns its prompt, schema and parser and knows
nothing of the embedded model. The embedded model keeps, per interface name, an
`AnswerWriter` in `ANSWER_WRITERS` (a `vlmsearch.registry.Registry`, entry-point group
``vlmsearch.answer_writers``; `register_answer_writer`): how to recognise that interface's
requests from their words (`marker`, `read`, `values_from_schema`) and how a chat model
would answer them (`write`, or `entry` for a JSON answer). `query_vlm` through an interface
with no writer raises `NoAnswerWriterError` (`EmbeddedVLM.check_interface`); the paper's six
writers are in `formats`.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from vlmsearch.registry import Registry
from vlmsearch.vlm.base import AttributeQuery, CapabilityError, Choice
from vlmsearch.vlm.embedded.answers import AnswerContext

__all__ = [
    "attributes_from_prompt",
]

W = TypeVar("W", bound="type[AnswerWriter]")


@dataclass(frozen=True)
class Question:
    """What a request asks, as the embedded VLM's reader understood it from its words.

    `format` is the interface's name; `attributes` the attributes with their value sets (in
    the request's order); `k` is Verbalized-Top-k's number of guesses and `labels`
    Token-Logprob's option letters (other interfaces leave the defaults).
    """

    format: str
    attributes: tuple[AttributeQuery, ...]
    k: int = 3
    labels: tuple[str, ...] = ()


class NoAnswerWriterError(CapabilityError):
    """The embedded VLM was asked through an interface it has no answer writer for."""


# the attribute lines "- name: v1, v2, ..." the JSON interfaces' prompts list
# (`interfaces.base.attribute_block`), read back
_ATTRIBUTE_LINE = re.compile(r"^[ \t]*[-*][ \t]*([^:\n]+?)[ \t]*:[ \t]*(.+?)[ \t]*$", re.M)


def attributes_from_prompt(prompt: str) -> tuple[AttributeQuery, ...]:
    """The attributes of every "- name: v1, v2, ..." line with at least two values."""
    out = []
    for name, values in _ATTRIBUTE_LINE.findall(prompt):
        vals = tuple(v.strip() for v in values.split(",") if v.strip())
        if len(vals) >= 2:
            out.append(AttributeQuery(name.strip(), vals))
    return tuple(out)


class AnswerWriter(ABC):
    """The embedded VLM's reader and writer of one interface's requests (registered by name).

    Subclasses set `marker` (and `values_from_schema`) so the reader recognises the format,
    and write answers in `write` (or `entry`, for a `JSONAnswerWriter`). The model builds a
    writer with the name it is registered under (`interface`); writers hold no other state.
    """

    #: The wording of the interface's prompt that names its answer format: the reader
    #: searches the system and user text for every registered writer's marker and takes the
    #: one found first in the text (ties: by interface name). None: recognised from the JSON
    #: schema only (`values_from_schema`).
    marker: ClassVar[re.Pattern[str] | None] = None

    def __init__(self, interface: str) -> None:
        self.interface = interface

    def read(
        self,
        prompt: str,
        match: re.Match[str],
        schema_attributes: tuple[AttributeQuery, ...],
    ) -> Question | None:
        """What a prompt in which `marker` matched (`match`) asks, or None if unclear.

        Default: the attribute lines "- name: v1, v2, ..." in the user prompt, else the
        attributes the request's JSON schema implies (`schema_attributes`, may be empty).
        """
        attrs = attributes_from_prompt(prompt) or schema_attributes
        return Question(self.interface, attrs) if attrs else None

    def values_from_schema(self, prop: Mapping[str, Any]) -> list[str] | None:
        """The value names of one attribute's entry in a JSON schema shaped like this
        interface's answers, or None when the entry has another shape.

        Shapes must not overlap between writers: a schema is read as the one interface whose
        writer claims every attribute entry.
        """
        return None

    @abstractmethod
    def write(
        self, question: Question, readings: Mapping[str, np.ndarray], ctx: AnswerContext
    ) -> list[Choice]:
        """The n choices answering `question`, written from the model's readings r.

        `readings[name]` is the model's distribution over an attribute's values (perception
        plus failure model); `ctx` carries the sampling parameters, the request's random
        generator (draw from it in a fixed order) and the answer quirks' constants, and
        writes JSON or letter choices.
        """


class JSONAnswerWriter(AnswerWriter):
    """A writer of JSON answers: one object of `entry` per attribute, the same in each choice."""

    def write(
        self, question: Question, readings: Mapping[str, np.ndarray], ctx: AnswerContext
    ) -> list[Choice]:
        return ctx.json_choices(
            {a.name: self.entry(a, readings[a.name], question, ctx) for a in question.attributes}
        )

    @abstractmethod
    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        """One attribute's entry of the JSON answer, written from reading `r`."""


#: Interface name -> `AnswerWriter` class; filled by `register_answer_writer` (the paper's six
#: in `formats`) and by the entry-point group ``vlmsearch.answer_writers``.
ANSWER_WRITERS: Registry[type[AnswerWriter]] = Registry(
    "embedded answer writer", "vlmsearch.answer_writers"
)


def register_answer_writer(name: str, *, replace: bool = False) -> Callable[[W], W]:
    """Class decorator: the embedded VLM answers interface `name` with this `AnswerWriter`.

    ``register_answer_writer("toy")(ToyWriter)`` registers without the decorator syntax; a
    name registered twice raises `ConfigError` unless `replace`.
    """

    def add(cls: W) -> W:
        if not (isinstance(cls, type) and issubclass(cls, AnswerWriter)):
            raise TypeError(f"an answer writer must subclass AnswerWriter, got {cls!r}")
        ANSWER_WRITERS.register(name, cls, replace=replace)
        return cls

    return add


def answer_writer(interface: str) -> AnswerWriter:
    """The writer of `interface` (a name), or `NoAnswerWriterError` saying how to add one."""
    key = interface.lower()
    found = key in ANSWER_WRITERS  # `Registry.get` would raise: its [] raises ConfigError
    cls = ANSWER_WRITERS[key] if found else None
    if not (isinstance(cls, type) and issubclass(cls, AnswerWriter)):
        raise NoAnswerWriterError(
            f"the embedded VLM has no answer writer for interface {interface!r} "
            f"(it answers: {', '.join(ANSWER_WRITERS.names()) or 'none'}); register one with "
            "vlmsearch.vlm.embedded.register_answer_writer"
        )
    return cls(key)
