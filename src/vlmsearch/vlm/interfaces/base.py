"""What every elicitation interface is: one class holding its prompt, schema, parser and the
embedded VLM's answer writer, registered by name in `INTERFACES`.

`ElicitationInterface` has two faces. Towards any backend it builds chat requests
(`build_requests`: `_prompt`, `_schema`, `sampling`) and parses the answers to one categorical
q per attribute (`parse`). Towards the embedded VLM, which reads only the words of a request,
it says how to recognise its own requests (`format_marker`, `question_from_prompt`,
`values_from_schema`) and how a chat model would answer them (`write_embedded_answer`), so a
new interface is one class plus `INTERFACES.register(name, cls)` and the embedded VLM answers
it with no edit of its own.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    Choice,
    SamplingParams,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.errors import RefusalError
from vlmsearch.vlm.interfaces.parsing import attribute_entry, load_json_answer

if TYPE_CHECKING:  # pragma: no cover - typing only
    from vlmsearch.vlm.embedded.answers import AnswerWriter

__all__ = [
    "FULL_CAPABILITIES",
    "INTERFACES",
    "SYSTEM_PROMPT",
    "ElicitationInterface",
    "Question",
    "attribute_block",
    "attributes_from_prompt",
    "check_attributes",
    "object_schema",
]

#: Name -> interface class; filled by ``@INTERFACES.register(name)`` in the family modules and
#: by the entry-point group ``vlmsearch.interfaces`` of third-party packages.
INTERFACES: Registry[type[ElicitationInterface]] = Registry("interface", "vlmsearch.interfaces")

#: What `build_requests` assumes when it is not told the backend's capabilities.
FULL_CAPABILITIES = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)

#: The system message of every interface.
SYSTEM_PROMPT = (
    "You are a vision assistant. You are shown one image of a single object on a plain "
    "grey background. Judge only what is visible in the image and answer strictly in "
    "the requested format."
)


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


# -- the attribute block: written into prompts, read back by the embedded VLM ---------------

_ATTRIBUTE_LINE = re.compile(r"^[ \t]*[-*][ \t]*([^:\n]+?)[ \t]*:[ \t]*(.+?)[ \t]*$", re.M)


def attribute_block(attributes: Sequence[AttributeQuery]) -> str:
    """One line "- name: v1, v2, ..." per attribute (the JSON interfaces' prompts list them so)."""
    return "\n".join(f"- {a.name}: {', '.join(a.values)}" for a in attributes)


def attributes_from_prompt(prompt: str) -> tuple[AttributeQuery, ...]:
    """The attributes of every "- name: v1, v2, ..." line with at least two values."""
    out = []
    for name, values in _ATTRIBUTE_LINE.findall(prompt):
        vals = tuple(v.strip() for v in values.split(",") if v.strip())
        if len(vals) >= 2:
            out.append(AttributeQuery(name.strip(), vals))
    return tuple(out)


def object_schema(properties: dict[str, Any]) -> dict[str, Any]:
    """A strict JSON-schema object with every property required."""
    return {
        "type": "object",
        "properties": properties,
        "required": list(properties),
        "additionalProperties": False,
    }


def check_attributes(attributes: Sequence[AttributeQuery]) -> tuple[AttributeQuery, ...]:
    """The attributes as a tuple; none, a repeated name or fewer than two values raise."""
    attrs = tuple(attributes)
    if not attrs:
        raise ConfigError("ask about at least one attribute")
    names = [a.name for a in attrs]
    if len(set(names)) != len(names):
        raise ConfigError(f"attribute asked twice: {names}")
    for a in attrs:
        if len(a.values) < 2:
            raise ConfigError(f"attribute {a.name!r} needs at least two values")
        if len({v.lower() for v in a.values}) != len(a.values):
            raise ConfigError(f"attribute {a.name!r} has repeated values")
    return attrs


class ElicitationInterface(ABC):
    """One way of asking a VLM for uncertainty: requests out, distributions back.

    Subclasses are frozen dataclasses whose fields are their parameters; they set `name`,
    build prompts in `_prompt`/`_schema` and parse one answer per image (`_parse_entry` for
    JSON answers, or `parse`). For the embedded VLM they set `format_marker` (and
    `values_from_schema`) and write answers (`embedded_entry` for JSON answers, or
    `write_embedded_answer`); the hooks are class methods because the embedded VLM reads a
    request before any interface instance exists.
    """

    name: ClassVar[str]
    #: Ask several attributes of one image in a single request.
    multi_attribute: ClassVar[bool] = True
    #: The wording of this interface's prompt that names its answer format: the embedded VLM
    #: searches the system and user text for every registered interface's marker and takes
    #: the one found first in the text (ties: by interface name). None: recognised from the
    #: JSON schema only (`values_from_schema`).
    format_marker: ClassVar[re.Pattern[str] | None] = None

    def check(self, capabilities: Capabilities) -> None:  # noqa: B027 - optional hook
        """Raise `CapabilityError` if a backend with `capabilities` cannot serve this interface."""

    def sampling(self, seed: int, attributes: Sequence[AttributeQuery]) -> SamplingParams:
        return SamplingParams(n=1, temperature=0.0, seed=seed)

    @abstractmethod
    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str: ...

    @abstractmethod
    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any] | None: ...

    # -- requests ------------------------------------------------------------------------------

    def build_requests(
        self,
        image: np.ndarray,
        attributes: Sequence[AttributeQuery],
        seed: int,
        *,
        capabilities: Capabilities | None = None,
    ) -> list[VLMRequest]:
        """The chat requests that ask `attributes` of `image` (one, unless documented otherwise)."""
        caps = FULL_CAPABILITIES if capabilities is None else capabilities
        self.check(caps)
        attrs = check_attributes(attributes)
        groups = [attrs] if self.multi_attribute else [(a,) for a in attrs]
        return [self._request(image, g, seed, caps) for g in groups]

    def _request(
        self,
        image: np.ndarray,
        attrs: tuple[AttributeQuery, ...],
        seed: int,
        caps: Capabilities,
    ) -> VLMRequest:
        return VLMRequest(
            image=image,
            attributes=attrs,
            interface=self.name,
            prompt=self._prompt(attrs),
            system_prompt=SYSTEM_PROMPT,
            json_schema=self._schema(attrs) if caps.json_schema else None,
            sampling=self.sampling(seed, attrs),
        )

    # -- answers -------------------------------------------------------------------------------

    def parse_answers(
        self,
        requests: Sequence[VLMRequest],
        responses: Sequence[VLMResponse],
        attributes: Sequence[AttributeQuery],
    ) -> dict[str, np.ndarray]:
        """`parse`, given the requests the answers reply to (`query_vlm` calls this).

        Default: the requests are not needed. An interface whose requests vary per seed
        (Token-Logprob's permuted option letters) reads them back here.
        """
        return self.parse(responses, attributes)

    def parse(
        self, responses: Sequence[VLMResponse], attributes: Sequence[AttributeQuery]
    ) -> dict[str, np.ndarray]:
        """Distributions per attribute (each in V_a's order, sums to 1) from the answers.

        JSON interfaces read the first choice of the first response.
        """
        attrs = check_attributes(attributes)
        if not responses or not responses[0].choices:
            raise RefusalError("the backend returned no answer", "")
        choice = responses[0].choices[0]
        data = load_json_answer(choice)
        return {
            a.name: self._parse_entry(attribute_entry(data, a, choice.text), a, choice.text)
            for a in attrs
        }

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        raise NotImplementedError  # pragma: no cover - JSON interfaces override

    # -- the embedded VLM: recognising a request -----------------------------------------------

    @classmethod
    def question_from_prompt(
        cls,
        prompt: str,
        match: re.Match[str],
        schema_attributes: tuple[AttributeQuery, ...],
    ) -> Question | None:
        """What a prompt in which `format_marker` matched (`match`) asks, or None if unclear.

        Default: the attribute lines of `attribute_block` in the user prompt, else the
        attributes the request's JSON schema implies (`schema_attributes`, may be empty).
        """
        attrs = attributes_from_prompt(prompt) or schema_attributes
        return Question(cls.name, attrs) if attrs else None

    @classmethod
    def values_from_schema(cls, prop: Mapping[str, Any]) -> list[str] | None:
        """The value names of one attribute's entry in a JSON schema shaped like this
        interface's answers (`_schema`), or None when the entry has another shape.

        Shapes must not overlap between interfaces: a schema is read as the one interface
        that claims every attribute entry.
        """
        return None

    # -- the embedded VLM: writing the answer --------------------------------------------------

    @classmethod
    def write_embedded_answer(
        cls,
        question: Question,
        readings: Mapping[str, np.ndarray],
        writer: AnswerWriter,
    ) -> list[Choice]:
        """The embedded VLM's n choices for `question`, written from its readings r.

        `readings[name]` is the model's distribution over an attribute's values (perception
        plus failure model); `writer` carries the sampling parameters, the request's random
        generator and the answer quirks' constants, and writes JSON or letter choices.
        Default (JSON interfaces): one object of `embedded_entry` per attribute, the same in
        each of the n choices.
        """
        return writer.json_choices(
            {
                a.name: cls.embedded_entry(a, readings[a.name], question, writer)
                for a in question.attributes
            }
        )

    @classmethod
    def embedded_entry(
        cls, attribute: AttributeQuery, r: np.ndarray, question: Question, writer: AnswerWriter
    ) -> Any:
        """One attribute's entry of a JSON answer written from reading `r`."""
        raise NotImplementedError(f"interface {cls.name!r} has no embedded answer writer")
