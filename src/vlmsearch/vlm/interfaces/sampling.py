"""Sampling-Consistency: n sampled answers; q from the counts, (count_v + .5) / (n + .5 K)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    SamplingParams,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.errors import MalformedAnswerError, RefusalError
from vlmsearch.vlm.interfaces.base import (
    FULL_CAPABILITIES,
    INTERFACES,
    ElicitationInterface,
    attribute_block,
    check_attributes,
    object_schema,
)
from vlmsearch.vlm.interfaces.parsing import attribute_entry, load_json_answer, value_index

__all__: list[str] = []


@INTERFACES.register("sampling")
@dataclass(frozen=True)
class SamplingConsistency(ElicitationInterface):
    """Sampling-Consistency: n answers sampled at temperature T; q_v = (count_v + .5) / (n + .5 K).

    One request with `n` choices when the backend supports n; otherwise n requests
    of one choice each, whose seeds are the n words SeedSequence(seed) generates
    (so they differ but are reproducible). A sample that is malformed for any attribute is
    dropped and n counts the valid ones; if fewer than half of the samples are
    valid the first sample's error is raised.
    """

    name: ClassVar[str] = "sampling"
    n: int = 20
    temperature: float = 1.0

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ConfigError("sampling needs n >= 1")
        if not 0.0 <= self.temperature <= 2.0:
            raise ConfigError("sampling temperature must be in [0, 2]")

    def sampling(self, seed: int, attributes: Sequence[AttributeQuery]) -> SamplingParams:
        return SamplingParams(n=self.n, temperature=self.temperature, max_tokens=200, seed=seed)

    def build_requests(
        self,
        image: np.ndarray,
        attributes: Sequence[AttributeQuery],
        seed: int,
        *,
        capabilities: Capabilities | None = None,
    ) -> list[VLMRequest]:
        caps = FULL_CAPABILITIES if capabilities is None else capabilities
        (req,) = super().build_requests(image, attributes, seed, capabilities=caps)
        if caps.n or self.n == 1:
            return [req]
        seeds = np.random.SeedSequence([seed]).generate_state(self.n, dtype=np.uint32)
        return [replace(req, sampling=replace(req.sampling, n=1, seed=int(s))) for s in seeds]

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        example = ", ".join(f'"{a.name}": "<one of its values>"' for a in attributes[:2])
        return (
            "For each attribute below, say which of its possible values describes the object in "
            "the image. Choose exactly one value per attribute.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            f"Answer with a JSON object that maps each attribute to the chosen value, like "
            f"{{{example}}}."
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        return object_schema(
            {a.name: {"type": "string", "enum": list(a.values)} for a in attributes}
        )

    def parse(
        self, responses: Sequence[VLMResponse], attributes: Sequence[AttributeQuery]
    ) -> dict[str, np.ndarray]:
        attrs = check_attributes(attributes)
        choices = [c for r in responses for c in r.choices]
        if not choices:
            raise RefusalError("the backend returned no answer", "")
        counts = {a.name: np.zeros(len(a.values)) for a in attrs}
        first_error: MalformedAnswerError | None = None
        valid = 0
        for choice in choices:
            try:
                data = load_json_answer(choice)
                idx = [
                    value_index(a, attribute_entry(data, a, choice.text), choice.text)
                    for a in attrs
                ]
            except MalformedAnswerError as exc:
                first_error = first_error or exc
                continue
            valid += 1
            for a, i in zip(attrs, idx, strict=True):
                counts[a.name][i] += 1.0
        if first_error is not None and 2 * valid < len(choices):
            raise first_error
        return {a.name: (counts[a.name] + 0.5) / (valid + 0.5 * len(a.values)) for a in attrs}
