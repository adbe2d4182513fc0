"""How the response cache serializes: the request key and `VLMResponse`/`Capabilities` as JSON.

Pure functions, no SQLite: `vlmsearch.vlm.cache` stores what these produce. The key covers
everything that determines an answer and never a credential.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from vlmsearch.util import image_digest
from vlmsearch.vlm.base import Capabilities, Choice, TokenLogprob, Usage, VLMRequest, VLMResponse
from vlmsearch.vlm.pricing import Pricing

__all__ = [
    "capabilities_from_dict",
    "capabilities_to_dict",
    "response_from_dict",
    "response_to_dict",
]


def request_key(backend: str, model: str, request: VLMRequest) -> str:
    """Hex SHA-256 of what determines an answer (never credentials).

    The image enters as its `util.image_digest` (SHA-256 of shape, dtype and bytes, the
    digest this key has always used), so caches written before keep hitting.
    """
    payload = {
        "backend": backend,
        "model": model,
        "interface": request.interface,
        "system": request.system_prompt,
        "prompt": request.prompt,
        "schema": request.json_schema,
        "image": image_digest(request.image),
        "sampling": dataclasses.asdict(request.sampling),
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def capabilities_to_dict(capabilities: Capabilities) -> dict[str, Any]:
    """JSON-ready fields of `capabilities` (pricing as a nested object or None)."""
    return dataclasses.asdict(capabilities)


def capabilities_from_dict(data: dict[str, Any]) -> Capabilities:
    """`Capabilities` from `capabilities_to_dict` output; fields it does not know are ignored,
    missing ones (caches written before `local` and `pricing`) take their defaults."""
    known = {f.name for f in dataclasses.fields(Capabilities)}
    fields = {k: v for k, v in data.items() if k in known}
    if isinstance(fields.get("pricing"), dict):
        fields["pricing"] = Pricing(**fields["pricing"])
    return Capabilities(**fields)


def response_to_dict(response: VLMResponse) -> dict[str, Any]:
    return {
        "model": response.model,
        "usage": dataclasses.asdict(response.usage),
        "latency_s": response.latency_s,
        "choices": [
            {
                "text": c.text,
                "finish_reason": c.finish_reason,
                "logprobs": None
                if c.logprobs is None
                else [
                    {"token": t.token, "logprob": t.logprob, "top": [list(x) for x in t.top]}
                    for t in c.logprobs
                ],
            }
            for c in response.choices
        ],
    }


def response_from_dict(data: dict[str, Any], *, cached: bool = False) -> VLMResponse:
    choices = tuple(
        Choice(
            text=c["text"],
            finish_reason=c["finish_reason"],
            logprobs=None
            if c["logprobs"] is None
            else tuple(
                TokenLogprob(
                    t["token"], float(t["logprob"]), tuple((str(a), float(b)) for a, b in t["top"])
                )
                for t in c["logprobs"]
            ),
        )
        for c in data["choices"]
    )
    return VLMResponse(
        choices=choices,
        model=data["model"],
        usage=Usage(**data["usage"]),
        latency_s=float(data["latency_s"]),
        cached=cached,
    )
