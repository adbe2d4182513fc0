"""What every elicitation interface is: one class holding its prompt, schema and parser,
registered by name in `INTERFACES`.

`ElicitationInterface` builds chat requests (`build_requests`: `_prompt`, `_schema`,
`sampling`) for any backend and parses the answers to one categorical q per attribute
(`parse`). It knows nothing of the backend that answers: the embedded VLM keeps its own
answer writer per interface name (`vlmsearch.vlm.embedded.register_answer_writer`), so a new
interface is one class plus `INTERFACES.register(name, cls)`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    SamplingParams,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.errors import RefusalError
from vlmsearch.vlm.interfaces.parsing import attribute_entry, load_json_answer

__all__ = [
    "attribute_block",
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


def attribute_block(attributes: Sequence[AttributeQuery]) -> str:
    """One line "- name: v1, v2, ..." per attribute (the JSON interfaces' prompts list them so)."""
    return "\n".join(f"- {a.name}: {', '.join(a.values)}" for a in attributes)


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
    JSON answers, or `parse`).
    """

    name: ClassVar[str]
    #: Ask several attributes of one image in a single request.
    multi_attribute: ClassVar[bool] = True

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
