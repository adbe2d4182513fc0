"""Validating an OpenAI chat-completions request body and rebuilding the `VLMRequest` (pure).

`parse_chat_request` checks every field the server reads (messages, exactly one base64 data
URL image, sampling parameters within bounds, response format) and raises `RequestError`
(answered as HTTP 400) with OpenAI's `param` and `code` for anything it cannot serve.
"""

from __future__ import annotations

import base64
import binascii
import io
import math
import re
from typing import Any

import numpy as np

from vlmsearch.errors import VlmsearchError
from vlmsearch.vlm.base import SamplingParams, VLMRequest

__all__ = [
    "MAX_COMPLETION_TOKENS",
    "MAX_IMAGE_PIXELS",
    "MAX_N",
    "MAX_TOP_LOGPROBS",
    "RequestError",
    "decode_image_url",
    "is_int",
    "is_json_media_type",
    "parse_chat_request",
]

#: Largest decoded image accepted (pixels); guards against decompression bombs.
MAX_IMAGE_PIXELS = 4096 * 4096
#: Bounds on request parameters (OpenAI's where it has one).
MAX_N = 128
MAX_TOP_LOGPROBS = 20
MAX_COMPLETION_TOKENS = 100_000
_IMAGE_FORMATS = {"png": "PNG", "jpeg": "JPEG", "jpg": "JPEG", "webp": "WEBP"}
_DATA_URL = re.compile(r"^data:image/([a-zA-Z0-9.+-]+);base64,(.*)$", re.DOTALL)


class RequestError(VlmsearchError, ValueError):
    """A chat request the server cannot serve (answered as HTTP 400)."""

    def __init__(self, message: str, param: str | None = None, code: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.param = param
        self.code = code


def is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def is_json_media_type(content_type: str | None) -> bool:
    """True for a JSON request body's Content-Type (or none sent, as by a bare HTTP client).

    ``application/json`` or ``application/*+json``, parameters (charset) ignored; anything
    else, text/plain included, is answered 415 rather than read as JSON anyway.
    """
    if content_type is None:
        return True
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (
        media.startswith("application/") and media.endswith("+json")
    )


def _is_number(x: object) -> bool:
    return (is_int(x) or isinstance(x, float)) and math.isfinite(x)  # type: ignore[arg-type]


def _get_int(body: dict[str, Any], name: str, default: int, lo: int, hi: int) -> int:
    value = body.get(name)
    if value is None:
        return default
    if not is_int(value) or not lo <= value <= hi:
        raise RequestError(f"'{name}' must be an integer in [{lo}, {hi}]", name, "invalid_value")
    return int(value)


def decode_image_url(url: object, param: str) -> np.ndarray:
    """RGB uint8 array from a base64 `data:image/png|jpeg|webp` URL, or RequestError."""
    if not isinstance(url, str):
        raise RequestError("image_url.url must be a string", param, "invalid_type")
    match = _DATA_URL.match(url.strip())
    if match is None:
        raise RequestError(
            "image_url must be a base64 data URL (data:image/png;base64,...); "
            "this server fetches nothing from the network",
            param,
            "invalid_image_url",
        )
    fmt = _IMAGE_FORMATS.get(match.group(1).lower())
    if fmt is None:
        raise RequestError(
            f"unsupported image type {match.group(1)[:20]!r}", param, "invalid_image_format"
        )
    try:
        data = base64.b64decode("".join(match.group(2).split()), validate=True)
    except (binascii.Error, ValueError):
        raise RequestError("image data is not valid base64", param, "invalid_base64") from None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
            if w * h > MAX_IMAGE_PIXELS or w < 1 or h < 1:
                raise RequestError(
                    f"image is {w}x{h}; at most {MAX_IMAGE_PIXELS} pixels allowed",
                    param,
                    "image_too_large",
                )
            if im.format != fmt and not (fmt == "JPEG" and im.format == "MPO"):
                raise RequestError(
                    f"image data is {im.format}, not the {fmt} the data URL declares",
                    param,
                    "invalid_image_format",
                )
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except RequestError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, Image.DecompressionBombError):
        raise RequestError("image data is not a readable image", param, "invalid_image") from None


def _content_parts(
    content: object, param: str, *, allow_image: bool
) -> tuple[list[str], list[tuple[str, dict[str, Any]]]]:
    """(texts, [(param, image part)]) of one message's content; raises RequestError."""
    if isinstance(content, str):
        return [content], []
    if not isinstance(content, list):
        raise RequestError("message content must be a string or a list of parts", param)
    texts: list[str] = []
    images: list[tuple[str, dict[str, Any]]] = []
    for j, part in enumerate(content):
        p = f"{param}[{j}]"
        if not isinstance(part, dict):
            raise RequestError("a content part must be an object", p, "invalid_type")
        kind = part.get("type")
        if kind == "text":
            text = part.get("text")
            if not isinstance(text, str):
                raise RequestError("a text part needs a string 'text'", f"{p}.text", "invalid_type")
            texts.append(text)
        elif kind == "image_url" and allow_image:
            images.append((p, part))
        else:
            raise RequestError(
                f"unsupported content part type {str(kind)[:30]!r}", f"{p}.type", "invalid_value"
            )
    return texts, images


def _image_of(part: dict[str, Any], param: str) -> np.ndarray:
    spec = part.get("image_url")
    url = spec.get("url") if isinstance(spec, dict) else spec
    return decode_image_url(url, f"{param}.image_url.url")


def _json_schema_of(body: dict[str, Any]) -> dict[str, Any] | None:
    fmt = body.get("response_format")
    if fmt is None:
        return None
    if not isinstance(fmt, dict):
        raise RequestError("'response_format' must be an object", "response_format")
    kind = fmt.get("type")
    if kind in ("text", "json_object"):
        return None
    if kind != "json_schema":
        raise RequestError(
            f"unsupported response_format type {str(kind)[:30]!r}",
            "response_format.type",
            "invalid_value",
        )
    spec = fmt.get("json_schema")
    schema = spec.get("schema") if isinstance(spec, dict) else None
    if not isinstance(schema, dict):
        raise RequestError(
            "response_format.json_schema.schema must be an object",
            "response_format.json_schema.schema",
        )
    return schema


def parse_chat_request(body: object) -> VLMRequest:
    """Rebuild a `VLMRequest` from an OpenAI chat-completions JSON body.

    System (and "developer") texts join into `system_prompt`, user texts into
    `prompt` (newline-separated); exactly one image is required. Unknown keys
    are ignored as OpenAI-compatible servers do; `interface` and `attributes`
    stay empty because the wire format has neither.
    """
    if not isinstance(body, dict):
        raise RequestError("the request body must be a JSON object")
    model = body.get("model")
    if not isinstance(model, str) or not model:
        raise RequestError("'model' must be a non-empty string", "model", "invalid_type")
    if body.get("stream"):
        raise RequestError("streaming is not supported", "stream", "unsupported_value")
    messages = body.get("messages")
    if not isinstance(messages, list) or not messages:
        raise RequestError("'messages' must be a non-empty list", "messages", "invalid_type")
    system: list[str] = []
    user: list[str] = []
    image: np.ndarray | None = None
    for i, msg in enumerate(messages):
        p = f"messages[{i}]"
        if not isinstance(msg, dict):
            raise RequestError("a message must be an object", p, "invalid_type")
        role = msg.get("role")
        if role in ("system", "developer"):
            texts, _ = _content_parts(msg.get("content"), f"{p}.content", allow_image=False)
            system += texts
        elif role == "user":
            texts, parts = _content_parts(msg.get("content"), f"{p}.content", allow_image=True)
            user += texts
            for ip, part in parts:
                if image is not None:
                    raise RequestError("send exactly one image", ip, "too_many_images")
                image = _image_of(part, ip)
        else:
            raise RequestError(
                "only system and user messages are supported", f"{p}.role", "invalid_value"
            )
    if image is None:
        raise RequestError("the user message must carry one image_url part", "messages")

    temperature = body.get("temperature")
    if temperature is None:
        temperature = 1.0  # OpenAI's default
    if not _is_number(temperature) or not 0.0 <= temperature <= 2.0:
        raise RequestError("'temperature' must be a number in [0, 2]", "temperature")
    logprobs = body.get("logprobs")
    if logprobs is None:
        logprobs = False
    if not isinstance(logprobs, bool):
        raise RequestError("'logprobs' must be a boolean", "logprobs", "invalid_type")
    top_logprobs = _get_int(body, "top_logprobs", 0, 0, MAX_TOP_LOGPROBS)
    if top_logprobs and not logprobs:
        raise RequestError("'top_logprobs' needs 'logprobs': true", "top_logprobs")
    max_tokens = _get_int(body, "max_completion_tokens", -1, 1, MAX_COMPLETION_TOKENS)
    if max_tokens < 0:
        max_tokens = _get_int(
            body, "max_tokens", SamplingParams.max_tokens, 1, MAX_COMPLETION_TOKENS
        )
    seed_value = body.get("seed")
    if seed_value is not None and (not is_int(seed_value) or not 0 <= seed_value < 2**63):
        raise RequestError("'seed' must be an integer in [0, 2**63)", "seed", "invalid_value")
    sampling = SamplingParams(
        n=_get_int(body, "n", 1, 1, MAX_N),
        temperature=float(temperature),
        logprobs=logprobs,
        top_logprobs=top_logprobs,
        max_tokens=max_tokens,
        seed=None if seed_value is None else int(seed_value),
    )
    return VLMRequest(
        image=image,
        attributes=(),
        interface="",
        prompt="\n".join(user),
        system_prompt="\n".join(system),
        json_schema=_json_schema_of(body),
        sampling=sampling,
    )
