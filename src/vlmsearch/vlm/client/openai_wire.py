"""The chat-completions wire format as the OpenAI backend speaks it (pure functions).

`chat_params` builds the keyword arguments of ``chat.completions.create`` from a
`VLMRequest`; `convert_completion` turns a ``ChatCompletion`` back into choices, usage and
model; the rest read a server's errors (`retry_after`, `status_message`) into one-line
messages. No network and no secrets here: transport, retries and the key live in
`vlmsearch.vlm.client.openai_backend`.
"""

from __future__ import annotations

import base64
import email.utils
import math
import os
import time
from typing import Any

from vlmsearch.vlm.base import Choice, TokenLogprob, Usage, VLMRequest

__all__ = [
    "BASE_URL_ENV",
    "OPENAI_API_BASE",
    "cause",
    "chat_params",
    "convert_completion",
    "is_openai_api",
    "one_line",
    "resolve_base_url",
    "retry_after",
    "schema_name",
    "should_retry",
    "status_message",
]

#: Where `base_url=None` goes when OPENAI_BASE_URL is unset (as the openai client does).
OPENAI_API_BASE = "https://api.openai.com/v1"
#: The environment variable the openai client reads its base URL from.
BASE_URL_ENV = "OPENAI_BASE_URL"


def resolve_base_url(base_url: str | None) -> str | None:
    """The server a backend talks to: `base_url`, else $OPENAI_BASE_URL, else None
    (api.openai.com), as the openai client resolves it; an empty variable counts as unset."""
    if base_url:
        return base_url.rstrip("/")
    env = os.environ.get(BASE_URL_ENV, "").strip()
    return env.rstrip("/") or None


def is_openai_api(base_url: str | None) -> bool:
    """Whether `base_url` (after `resolve_base_url`) is api.openai.com itself."""
    if base_url is None:
        return True
    from urllib.parse import urlsplit

    return (urlsplit(base_url).hostname or "").lower() == "api.openai.com"


def chat_params(
    request: VLMRequest,
    *,
    model: str,
    n: int,
    seed: int | None,
    image_detail: str | None = None,
    json_schema: bool = True,
    max_tokens_key: str = "max_tokens",
) -> dict[str, Any]:
    """The keyword arguments of `chat.completions.create` for `request` (no secrets).

    `json_schema`: send the interface's schema as strict structured output (the server
    supports it); `max_tokens_key`: "max_completion_tokens" for api.openai.com (which
    deprecates max_tokens), "max_tokens" for most local servers.
    """
    sp = request.sampling
    url = "data:image/png;base64," + base64.b64encode(request.image_png()).decode("ascii")
    image_part: dict[str, Any] = {"type": "image_url", "image_url": {"url": url}}
    if image_detail is not None:
        image_part["image_url"]["detail"] = image_detail
    messages: list[dict[str, Any]] = []
    if request.system_prompt:
        messages.append({"role": "system", "content": request.system_prompt})
    messages.append(
        {"role": "user", "content": [{"type": "text", "text": request.prompt}, image_part]}
    )
    params: dict[str, Any] = {
        "model": model,
        "messages": messages,
        "temperature": sp.temperature,
    }
    params[max_tokens_key] = sp.max_tokens
    if n > 1:
        params["n"] = n
    if seed is not None:
        params["seed"] = seed
    if sp.logprobs:
        params["logprobs"] = True
        if sp.top_logprobs > 0:
            params["top_logprobs"] = sp.top_logprobs
    if request.json_schema is not None and json_schema:
        params["response_format"] = {
            "type": "json_schema",
            "json_schema": {
                "name": schema_name(request.interface),
                "schema": request.json_schema,
                "strict": True,
            },
        }
    # Without json_schema support the interface's prompt (which states the
    # JSON format) is all the model gets; its parser checks the answer.
    return params


def schema_name(interface: str) -> str:
    name = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in interface)[:64]
    return name or "answer"


def one_line(text: str) -> str:
    return " ".join(text.split())


def cause(exc: BaseException) -> str:
    cause = exc.__cause__ or exc.__context__
    return type(cause).__name__ if cause is not None else type(exc).__name__


def status_message(exc: Any) -> str:
    body = getattr(exc, "body", None)
    if isinstance(body, dict) and isinstance(body.get("message"), str):
        return one_line(body["message"])[:300]
    return one_line(str(getattr(exc, "message", "")))[:300]


def _header(exc: Any, name: str) -> str | None:
    response = getattr(exc, "response", None)
    headers = getattr(response, "headers", None)
    if headers is None:
        return None
    value = headers.get(name)
    return None if value is None else str(value).strip()


def retry_after(exc: Any, now: float | None = None) -> float | None:
    """Seconds a server asked us to wait, or None when it did not say.

    Read from `retry-after-ms`, else `retry-after` as seconds or as an HTTP date (RFC 9110
    §10.2.3; a date in the past is 0 s). `now` is the clock for a date (default: now).
    """
    value = _header(exc, "retry-after-ms")
    if value is not None:
        try:
            seconds = float(value) / 1000.0
        except ValueError:
            seconds = math.nan
        if math.isfinite(seconds) and seconds >= 0:
            return seconds
    value = _header(exc, "retry-after")
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:
        try:
            when = email.utils.parsedate_to_datetime(value)
        except (TypeError, ValueError, IndexError):
            return None  # unreadable: fall back on our own backoff
        if when.tzinfo is None:  # HTTP dates are GMT
            return None
        seconds = max(0.0, when.timestamp() - (time.time() if now is None else now))
    return seconds if math.isfinite(seconds) and seconds >= 0 else None


def should_retry(exc: Any) -> bool | None:
    """The server's `x-should-retry` verdict (True / False), or None when it gave none."""
    value = _header(exc, "x-should-retry")
    if value is None:
        return None
    v = value.lower()
    return True if v == "true" else False if v == "false" else None


def convert_completion(completion: Any, fallback_model: str) -> tuple[list[Choice], Usage, str]:
    """`ChatCompletion` → (choices in index order, usage, model)."""
    raw_choices = getattr(completion, "choices", None)
    if not isinstance(raw_choices, list) or not raw_choices:
        raise ValueError("no choices")  # every chat completion has at least one
    choices: list[Choice] = []
    for ch in sorted(raw_choices, key=lambda c: c.index):
        msg = ch.message
        refusal = getattr(msg, "refusal", None)
        logprobs: tuple[TokenLogprob, ...] | None = None
        content_lp = getattr(ch.logprobs, "content", None) if ch.logprobs is not None else None
        if content_lp is not None:
            logprobs = tuple(
                TokenLogprob(
                    token=t.token,
                    logprob=float(t.logprob),
                    top=tuple((a.token, float(a.logprob)) for a in (t.top_logprobs or [])),
                )
                for t in content_lp
            )
        if refusal:
            choices.append(Choice(text=str(refusal), logprobs=logprobs, finish_reason="refusal"))
        else:
            choices.append(
                Choice(
                    text=msg.content or "",
                    logprobs=logprobs,
                    finish_reason=str(ch.finish_reason or "stop"),
                )
            )
    u = completion.usage
    usage = Usage()
    if u is not None:
        usage = Usage(int(u.prompt_tokens or 0), int(u.completion_tokens or 0))
    return choices, usage, str(completion.model or fallback_model)
