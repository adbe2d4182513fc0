"""Token-Logprob: options labelled A, B, C, ...; q from the answer token's top log-probabilities."""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    CapabilityError,
    SamplingParams,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.errors import InvalidScoreError, RefusalError, SchemaError, UnknownValueError
from vlmsearch.vlm.interfaces.base import (
    INTERFACES,
    ElicitationInterface,
    check_attributes,
)
from vlmsearch.vlm.interfaces.parsing import REFUSAL_RE

__all__ = [
    "option_order",
]

#: Token-Logprob: a label whose probability is below this (including a label absent
#: from `top_logprobs`) is raised to it before renormalizing over the K labels. It is
#: about the mass a chat model leaves on its 20th-ranked token, so an unlisted label
#: counts as unlikely, never impossible.
TOKEN_LOGPROB_EPS = 1e-4


def option_labels(k: int) -> tuple[str, ...]:
    """Single-token option labels A, B, C, ... for K values (K <= 26)."""
    if not 1 <= k <= 26:
        raise ConfigError(f"token-logprob needs 1 to 26 values, got {k}")
    return tuple(chr(ord("A") + i) for i in range(k))


def option_order(attribute: AttributeQuery, seed: int) -> tuple[int, ...]:
    """The order (indices into V_a) in which a permuting Token-Logprob request lists the
    values of `attribute`: a permutation drawn from `seed` and the attribute's name."""
    entropy = [int(seed) % 2**64, zlib.crc32(attribute.name.encode("utf-8"))]
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    return tuple(int(i) for i in rng.permutation(len(attribute.values)))


@INTERFACES.register("token-logprob")
@dataclass(frozen=True)
class TokenLogprobInterface(ElicitationInterface):
    """Token-Logprob: options labelled A, B, C, ...; the answer is one letter token.

    One attribute per request (the labels are per attribute). q = softmax over the
    K labels of the first answer token's `top_logprobs` (the chosen token counts
    too); tokens are matched after trimming spaces and a trailing ".", ")" or ":",
    case-sensitively (a lowercase "a" is the English article, not label A), and
    several tokens for one label add up. A label's probability is floored at
    `TOKEN_LOGPROB_EPS` before renormalizing. finish_reason "length" is expected
    (max_tokens is 1) and ignored. Needs a backend with logprobs.

    **Permuted letters.** A chat model prefers some letters (often "A") whatever the
    options; with `permute` the values are listed in a per-request order drawn from the
    request's seed and the attribute's name (`option_order`), so such a bias spreads over
    all values instead of always favouring the first, and `parse_answers` maps each letter
    back to the value it labelled before the distribution (in V_a's order) is fused.
    `permute=None` (default) permutes for remote backends and not for a local one
    (`Capabilities.local`: the embedded VLM, whose studies stay as they were) nor when
    `build_requests` is given no capabilities; set it with ``token-logprob:permute=true``
    or ``false``.
    """

    name: ClassVar[str] = "token-logprob"
    multi_attribute: ClassVar[bool] = False
    top_logprobs: int = 20
    permute: bool | None = None

    def permutes(self, capabilities: Capabilities | None) -> bool:
        """Whether requests to a backend with `capabilities` list the options permuted
        (by default: for a remote backend; not when no backend is named)."""
        if self.permute is not None:
            return bool(self.permute)
        return capabilities is not None and not capabilities.local

    def build_requests(
        self,
        image: np.ndarray,
        attributes: Sequence[AttributeQuery],
        seed: int,
        *,
        capabilities: Capabilities | None = None,
    ) -> list[VLMRequest]:
        reqs = super().build_requests(image, attributes, seed, capabilities=capabilities)
        if not self.permutes(capabilities):
            return reqs
        out = []
        for req in reqs:
            (a,) = req.attributes
            shown = AttributeQuery(a.name, tuple(a.values[i] for i in option_order(a, seed)))
            out.append(replace(req, attributes=(shown,), prompt=self._prompt((shown,))))
        return out

    def check(self, capabilities: Capabilities) -> None:
        if not capabilities.logprobs or capabilities.max_top_logprobs < 1:
            raise CapabilityError(
                "token-logprob needs a backend that returns token log-probabilities "
                "(top_logprobs); this one does not"
            )

    def sampling(self, seed: int, attributes: Sequence[AttributeQuery]) -> SamplingParams:
        return SamplingParams(
            n=1,
            temperature=0.0,
            logprobs=True,
            top_logprobs=self.top_logprobs,
            max_tokens=1,
            seed=seed,
        )

    def _request(
        self,
        image: np.ndarray,
        attrs: tuple[AttributeQuery, ...],
        seed: int,
        caps: Capabilities,
    ) -> VLMRequest:
        req = super()._request(image, attrs, seed, caps)
        top = max(1, min(self.top_logprobs, caps.max_top_logprobs))
        return replace(req, sampling=replace(req.sampling, top_logprobs=top))

    def parse_answers(
        self,
        requests: Sequence[VLMRequest],
        responses: Sequence[VLMResponse],
        attributes: Sequence[AttributeQuery],
    ) -> dict[str, np.ndarray]:
        """`parse`, reading each letter as the value its request listed under it (the
        order may be permuted) and returning q in V_a's order."""
        attrs = check_attributes(attributes)
        if len(requests) != len(attrs) or len(responses) != len(attrs):
            raise ConfigError(
                f"token-logprob parses one request and response per attribute: got "
                f"{len(requests)} requests, {len(responses)} responses, {len(attrs)} attributes"
            )
        out = {}
        for req, resp, a in zip(requests, responses, attrs, strict=True):
            shown = req.attributes[0] if len(req.attributes) == 1 else a
            if shown.name != a.name or sorted(shown.values) != sorted(a.values):
                raise ConfigError(f"token-logprob: the request does not ask about {a.name!r}")
            q_shown = self._parse_one(resp, shown)
            q = np.empty(len(a.values))
            for i, v in enumerate(shown.values):
                q[a.values.index(v)] = q_shown[i]
            out[a.name] = q
        return out

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        (a,) = attributes
        labels = option_labels(len(a.values))
        options = "\n".join(f"{lab}. {v}" for lab, v in zip(labels, a.values, strict=True))
        return (
            f"What is the {a.name} of the object in the image?\n\n{options}\n\n"
            "Answer with the letter of the correct option only."
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> None:
        return None

    def parse(
        self, responses: Sequence[VLMResponse], attributes: Sequence[AttributeQuery]
    ) -> dict[str, np.ndarray]:
        attrs = check_attributes(attributes)
        if len(responses) != len(attrs):
            raise ConfigError(
                f"token-logprob parses one response per attribute: got {len(responses)} "
                f"responses for {len(attrs)} attributes"
            )
        return {a.name: self._parse_one(r, a) for r, a in zip(responses, attrs, strict=True)}

    def _parse_one(self, response: VLMResponse, attr: AttributeQuery) -> np.ndarray:
        if not response.choices:
            raise RefusalError("the backend returned no answer", "")
        choice = response.choices[0]
        raw = choice.text
        if choice.finish_reason in ("refusal", "content_filter"):
            raise RefusalError(f"the model refused ({choice.finish_reason})", raw)
        if not raw.strip() and not choice.logprobs:
            raise RefusalError("empty answer", raw)
        if not choice.logprobs:
            raise SchemaError("the answer carries no token log-probabilities", raw)
        labels = option_labels(len(attr.values))
        first = choice.logprobs[0]
        entries = [(first.token, first.logprob), *first.top]
        mass = np.zeros(len(labels))
        seen: set[str] = set()
        for token, lp in entries:
            if isinstance(lp, bool) or not isinstance(lp, int | float) or math.isnan(lp):
                raise InvalidScoreError(f"log-probability {lp!r} of token {token!r}", raw)
            if lp > 1e-6:
                raise InvalidScoreError(f"log-probability {lp!r} of token {token!r} is > 0", raw)
            if token in seen:  # the chosen token is usually also listed in `top`
                continue
            seen.add(token)
            key = token.strip().rstrip(".):")
            if key in labels:
                mass[labels.index(key)] += math.exp(min(float(lp), 0.0))
        if not mass.any():
            if REFUSAL_RE.match(raw):
                raise RefusalError("the model refused", raw)
            raise UnknownValueError(
                f"{attr.name}: no option label ({labels[0]}-{labels[-1]}) among the answer's "
                "top tokens",
                raw,
            )
        q = np.maximum(mass, TOKEN_LOGPROB_EPS)
        return q / q.sum()
