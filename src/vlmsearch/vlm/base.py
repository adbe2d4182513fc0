"""The one narrow protocol every VLM backend implements.

A `VLMRequest` carries the image, the attribute(s) asked with their value
sets, the interface's chat prompt and JSON schema, and sampling parameters. A
`VLMResponse` carries one `Choice` per sample (text, optional token
log-probabilities, finish reason), token usage and latency. Backends declare
`Capabilities` up front so an interface that needs a missing one fails early
(`CapabilityError`) or falls back where documented (n samples by a loop).

Everything a backend needs is in the request; nothing about the scenario or
the attribute truth ever is.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from vlmsearch.errors import VlmsearchError
from vlmsearch.vlm.pricing import Pricing

__all__ = [
    "CAPABILITY_FLAGS",
    "attribute_queries",
    "check_interface",
    "decode_png",
    "encode_png",
    "parse_capabilities",
]


class BackendError(VlmsearchError, RuntimeError):
    """A backend could not answer (network failure after retries, server error, bad config)."""


class CapabilityError(VlmsearchError, ValueError):
    """An interface needs a capability (logprobs, n > 1, JSON schema) the backend lacks."""


@dataclass(frozen=True)
class AttributeQuery:
    """One attribute asked about, with its ordered value set V_a."""

    name: str
    values: tuple[str, ...]


def attribute_queries(vocabulary: Any) -> tuple[AttributeQuery, ...]:
    """One `AttributeQuery` per family of a `world.attributes.Vocabulary`, in its order."""
    return tuple(AttributeQuery(f.name, tuple(f.values)) for f in vocabulary)


@dataclass(frozen=True)
class SamplingParams:
    n: int = 1
    temperature: float = 0.0
    logprobs: bool = False
    top_logprobs: int = 0
    max_tokens: int = 400
    seed: int | None = None


@dataclass(frozen=True)
class VLMRequest:
    """A structured question about one image.

    `image` is an RGB uint8 array (H, W, 3); `prompt` is the user text the
    interface built; `json_schema` (or None for free text) is the structured
    output format requested.
    """

    image: np.ndarray
    attributes: tuple[AttributeQuery, ...]
    interface: str
    prompt: str
    system_prompt: str = ""
    json_schema: dict[str, Any] | None = None
    sampling: SamplingParams = field(default_factory=SamplingParams)

    def image_png(self) -> bytes:
        return encode_png(self.image)


@dataclass(frozen=True)
class TokenLogprob:
    """Log-probability of one generated token and its top alternatives."""

    token: str
    logprob: float
    top: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Choice:
    text: str
    logprobs: tuple[TokenLogprob, ...] | None = None
    finish_reason: str = "stop"


@dataclass(frozen=True)
class Usage:
    prompt_tokens: int = 0
    completion_tokens: int = 0

    def __add__(self, other: Usage) -> Usage:
        return Usage(
            self.prompt_tokens + other.prompt_tokens,
            self.completion_tokens + other.completion_tokens,
        )


@dataclass(frozen=True)
class VLMResponse:
    """A backend's answer. `retries` counts the HTTP attempts beyond the first that it
    took and `wait_s` the seconds spent waiting on rate limits and backoff (remote
    backends; 0 for the embedded VLM and for answers replayed from a cache)."""

    choices: tuple[Choice, ...]
    model: str
    usage: Usage = field(default_factory=Usage)
    latency_s: float = 0.0
    cached: bool = False
    retries: int = 0
    wait_s: float = 0.0


@dataclass(frozen=True)
class Capabilities:
    """What a backend supports and what it is, declared up front (read, never probed).

    * `logprobs`, `max_top_logprobs`: token log-probabilities of the answer, with up to that
      many alternatives per token (Token-Logprob needs them);
    * `n`: several samples in one call (without it Sampling sends n requests);
    * `json_schema`: structured output constrained by a JSON schema;
    * `local`: the backend runs in this process (the embedded VLM): no network, no cost,
      CPU-bound. Callers ask `is_local(backend)` instead of testing names: a local backend
      needs no confirmation before a study and gains nothing from I/O threads;
    * `pricing`: the model's list price (`vlm.pricing.Pricing`, USD per million prompt and
      completion tokens) when the backend knows it, else None, meaning *unknown*, not free.
      A local backend costs nothing and declares no pricing; the OpenAI backend fills it
      from `vlm.pricing.price_for(model)` or its price arguments.
    """

    logprobs: bool = False
    max_top_logprobs: int = 0
    n: bool = False
    json_schema: bool = False
    local: bool = False
    pricing: Pricing | None = None


#: What ``--capabilities`` may declare a server lacks, and the `Capabilities` it turns off.
CAPABILITY_FLAGS: dict[str, str] = {
    "no-n": "n",
    "no-logprobs": "logprobs",
    "no-json-schema": "json_schema",
}


def parse_capabilities(text: str | None, base: Capabilities) -> Capabilities:
    """`base` without what a comma list of `CAPABILITY_FLAGS` says the server lacks.

    ``"no-n,no-logprobs"`` (Ollama, llama.cpp): samples by repeated calls, no
    Token-Logprob. Empty or None: `base`. An unknown flag raises `VlmsearchError`-family
    `CapabilityError` naming the known ones.
    """
    if text is None or not text.strip():
        return base
    changes: dict[str, Any] = {}
    for item in text.split(","):
        flag = item.strip().lower()
        if flag not in CAPABILITY_FLAGS:
            raise CapabilityError(
                f"unknown capability {item.strip()!r} in --capabilities {text!r}; "
                f"known: {', '.join(CAPABILITY_FLAGS)}"
            )
        changes[CAPABILITY_FLAGS[flag]] = False
        if flag == "no-logprobs":
            changes["max_top_logprobs"] = 0
    return replace(base, **changes)


@runtime_checkable
class Backend(Protocol):
    """What a VLM backend implements: declared capabilities and one method.

    Optionally a backend also has ``check_interface(name)``, which raises `CapabilityError`
    when it cannot answer interface `name` at all (the embedded VLM without an answer writer
    for it); `check_interface` calls it before any request is sent.
    """

    name: str
    model: str
    capabilities: Capabilities

    def complete(self, request: VLMRequest) -> VLMResponse: ...


def check_interface(backend: object, interface: str) -> None:
    """Raise `CapabilityError` if `backend` declares (``check_interface``) it cannot answer
    `interface`; a backend without the hook is assumed to answer any interface."""
    check = getattr(backend, "check_interface", None)
    if callable(check):
        check(interface)


def check_attributes(backend: object, attributes: Sequence[AttributeQuery]) -> None:
    """Raise `CapabilityError` if `backend` declares (``check_attributes``) that it cannot
    perceive one of `attributes` (the embedded VLM and a family it does not read); a backend
    without the hook is asked about any family by its name and values."""
    check = getattr(backend, "check_attributes", None)
    if callable(check):
        check(tuple(attributes))


def is_local(backend: object) -> bool:
    """True when `backend` declares `Capabilities.local` (runs in-process: free, CPU-bound)."""
    return bool(getattr(getattr(backend, "capabilities", None), "local", False))


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an RGB uint8 image (what a chat VLM is sent as a data URL)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def decode_png(data: bytes) -> np.ndarray:
    """RGB uint8 array from PNG (or any Pillow-readable) bytes."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)
