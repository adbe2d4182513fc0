"""OpenAI-compatible chat-completions server for any backend (default: the embedded VLM).

`create_app` builds a FastAPI app with `POST /v1/chat/completions` and
`GET /v1/models`, so the OpenAI backend (and any OpenAI client) can be tested
end to end over real HTTP. Bad input gets OpenAI-shaped JSON errors (400, 413, 415)
and never stops the server; a `fault` hook rewrites answers or status codes for
fault-injection tests. `ServerThread` runs an app on 127.0.0.1 in a thread.
Request validation is `vlm.serve.request_body` (its names are re-exported here); this
module builds the responses, the app and the thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from vlmsearch.errors import ConfigError, VlmsearchError
from vlmsearch.vlm.base import Backend, Choice, VLMRequest, VLMResponse
from vlmsearch.vlm.description_llm import answer_parser_request, is_parser_request
from vlmsearch.vlm.family_proposal import answer_family_request, is_family_request
from vlmsearch.vlm.serve.provider_sim import ProviderSim
from vlmsearch.vlm.serve.request_body import (
    RequestError,
    is_int,
    is_json_media_type,
    parse_chat_request,
)

# Module-level on purpose: FastAPI resolves the endpoints' (string) annotations
# such as `Request` in this module's globals.
try:
    from fastapi import FastAPI, Request
    from fastapi.responses import JSONResponse
    from starlette.concurrency import run_in_threadpool
    from starlette.exceptions import HTTPException as StarletteHTTPException
except ImportError:  # pragma: no cover - the 'server' extra is missing; create_app says so
    _HAVE_FASTAPI = False
else:
    _HAVE_FASTAPI = True

__all__ = [
    "DEFAULT_MAX_BODY_BYTES",
    "Fault",
    "FaultHook",
    "ServerThread",
    "completion_body",
    "create_app",
    "error_body",
    "set_nodelay",
]

DEFAULT_MAX_BODY_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class Fault:
    """What a fault hook may do to one request instead of (or to) the real answer.

    `status` answers that HTTP error (e.g. 429, 503) without calling the
    backend; otherwise `text` replaces every choice's content (dropping its
    logprobs), `refusal` answers as an OpenAI refusal (content null), and
    `finish_reason` overrides the finish reason (e.g. "length" for a truncated
    answer). `delay_s` sleeps before answering (timeout tests); `retry_after`
    adds that Retry-After header (seconds) to a status answer, and `headers` any others
    as (name, value) pairs (a Retry-After HTTP date, x-should-retry).
    """

    text: str | None = None
    refusal: str | None = None
    finish_reason: str | None = None
    status: int | None = None
    delay_s: float = 0.0
    retry_after: float | None = None
    headers: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.status is not None and not 400 <= self.status <= 599:
            raise ConfigError(f"a fault status must be an HTTP error (400-599), got {self.status}")
        if not (self.delay_s >= 0 and math.isfinite(self.delay_s)):
            raise ConfigError(f"a fault delay must be >= 0 seconds, got {self.delay_s}")


#: Called with each parsed JSON request body; a str replaces the answer text,
#: a `Fault` does what it says, None leaves the request alone.
FaultHook = Callable[[dict[str, Any]], "str | Fault | None"]


# -- response building (pure) --------------------------------------------------------------


def _finite_logprob(x: float) -> float:
    # JSON has no -inf/NaN; -9999.0 is OpenAI's own "very unlikely" value.
    return float(x) if math.isfinite(x) else -9999.0


def _token_entry(token: str, logprob: float) -> dict[str, Any]:
    return {
        "token": token,
        "logprob": _finite_logprob(logprob),
        "bytes": list(token.encode("utf-8")),
    }


def _estimate_tokens(text: str) -> int:
    return max(1, (len(text) + 3) // 4)


def completion_body(
    response: VLMResponse,
    request: VLMRequest,
    *,
    model: str,
    fault: Fault | None = None,
) -> dict[str, Any]:
    """The OpenAI `chat.completion` JSON for a backend's `VLMResponse`.

    A choice with finish_reason "refusal" is sent the way OpenAI sends one
    (content null, `message.refusal` set, finish_reason "stop"). When the
    backend reports no usage, tokens are estimated at 4 characters a token
    plus 85 for the image, so clients' cost meters see plausible counts.
    """
    sp = request.sampling
    choices: list[dict[str, Any]] = []
    for i, ch in enumerate(response.choices):
        text: str | None = ch.text
        finish = ch.finish_reason or "stop"
        refusal: str | None = None
        logprobs = ch.logprobs
        if fault is not None and fault.text is not None:
            text, logprobs = fault.text, None
        if fault is not None and fault.refusal is not None:
            refusal, logprobs = fault.refusal, None
        if fault is not None and fault.finish_reason is not None:
            finish = fault.finish_reason
        if finish == "refusal":
            refusal, finish = (refusal if refusal is not None else text), "stop"
        if refusal is not None:
            text = None
        lp: dict[str, Any] | None = None
        if sp.logprobs and logprobs is not None:
            lp = {
                "content": [
                    {
                        **_token_entry(t.token, t.logprob),
                        "top_logprobs": [_token_entry(a, b) for a, b in t.top[: sp.top_logprobs]],
                    }
                    for t in logprobs
                ],
                "refusal": None,
            }
        choices.append(
            {
                "index": i,
                "message": {"role": "assistant", "content": text, "refusal": refusal},
                "finish_reason": finish,
                "logprobs": lp,
            }
        )
    usage = response.usage
    prompt_tokens, completion_tokens = usage.prompt_tokens, usage.completion_tokens
    if prompt_tokens == 0 and completion_tokens == 0:
        prompt_tokens = _estimate_tokens(request.system_prompt + request.prompt) + 85
        completion_tokens = sum(
            _estimate_tokens(c["message"]["content"] or c["message"]["refusal"] or "")
            for c in choices
        )
    return {
        "id": f"chatcmpl-{uuid.uuid4().hex}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "system_fingerprint": "vlmsearch",
        "choices": choices,
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def error_body(
    message: str, type_: str, param: str | None = None, code: str | None = None
) -> dict[str, Any]:
    return {"error": {"message": message, "type": type_, "param": param, "code": code}}


_STATUS_TYPES = {
    400: "invalid_request_error",
    401: "authentication_error",
    404: "not_found_error",
    405: "invalid_request_error",
    408: "timeout",
    413: "invalid_request_error",
    415: "invalid_request_error",
    429: "rate_limit_error",
}


# -- the app -------------------------------------------------------------------------------


def create_app(
    backend: Backend | None = None,
    *,
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES,
    model_name: str | None = None,
    fault: FaultHook | None = None,
    provider: ProviderSim | None = None,
) -> FastAPI:
    """FastAPI app serving `backend` (default `EmbeddedVLM()`) as OpenAI chat completions.

    One model is served, named `model_name` (default `backend.model`): a request for
    any other model is answered 404 ``model_not_found``, as ``GET /v1/models/{id}`` is.
    Requests carry no credentials this server needs: an Authorization header is ignored
    and never logged. `provider` (`vlm.serve.provider_sim.ProviderSim`) adds a hosted provider's
    latency and rate limit (429 with Retry-After) in front of `fault` and the backend;
    GET /health reports its counts.
    """
    if not _HAVE_FASTAPI:  # pragma: no cover - depends on the environment
        raise ConfigError("the server needs FastAPI and uvicorn: pip install 'vlmsearch[server]'")
    if not is_int(max_body_bytes) or max_body_bytes < 1:
        raise ConfigError(f"max_body_bytes must be a positive integer, got {max_body_bytes!r}")
    if backend is None:
        from vlmsearch.vlm.embedded.model import EmbeddedVLM

        backend = EmbeddedVLM()
    served: Backend = backend
    name = model_name or served.model
    created = int(time.time())

    app = FastAPI(title="vlmsearch OpenAI-compatible VLM server", docs_url=None, redoc_url=None)

    def error(
        status: int,
        message: str,
        param: str | None = None,
        code: str | None = None,
        headers: dict[str, str] | None = None,
    ) -> JSONResponse:
        type_ = _STATUS_TYPES.get(
            status, "server_error" if status >= 500 else "invalid_request_error"
        )
        return JSONResponse(error_body(message, type_, param, code), status, headers=headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error(exc.status_code, str(exc.detail))

    @app.exception_handler(Exception)
    async def _any_error(request: Request, exc: Exception) -> JSONResponse:  # pragma: no cover
        return error(500, f"internal server error ({type(exc).__name__})")

    @app.get("/health")
    async def health() -> dict[str, Any]:
        out: dict[str, Any] = {"status": "ok", "model": name}
        if provider is not None:
            st = provider.stats()
            out.update(admitted=st.admitted, rate_limited=st.rate_limited)
        return out

    @app.get("/v1/models")
    async def list_models() -> dict[str, Any]:
        return {
            "object": "list",
            "data": [{"id": name, "object": "model", "created": created, "owned_by": "vlmsearch"}],
        }

    @app.get("/v1/models/{model_id:path}", response_model=None)
    async def get_model(model_id: str) -> dict[str, Any] | JSONResponse:
        if model_id != name:
            return error(404, f"model {model_id[:80]!r} not found", "model", "model_not_found")
        return {"id": name, "object": "model", "created": created, "owned_by": "vlmsearch"}

    async def read_body(request: Request) -> bytes | JSONResponse:
        too_big = error(
            413, f"request body exceeds {max_body_bytes} bytes", None, "request_too_large"
        )
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > max_body_bytes:
            return too_big
        chunks: list[bytes] = []
        size = 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > max_body_bytes:
                return too_big
            chunks.append(chunk)
        return b"".join(chunks)

    def parser_reply(body: dict[str, Any], answer: Callable[[dict[str, Any]], str]) -> JSONResponse:
        if body.get("model") != name:
            shown = str(body.get("model"))[:80]
            return error(404, f"model {shown!r} not found", "model", "model_not_found")
        try:
            text = answer(body)
        except VlmsearchError as exc:
            return error(400, " ".join(str(exc).split())[:500], None, type(exc).__name__)
        injected = fault(body) if fault is not None else None
        if isinstance(injected, str):
            text = injected
        elif injected is not None and injected.text is not None:
            text = injected.text
        request = VLMRequest(np.zeros((1, 1, 3), np.uint8), (), "parser", "")
        response = VLMResponse(choices=(Choice(text),), model=name)
        return JSONResponse(completion_body(response, request, model=name))

    @app.post("/v1/chat/completions", response_model=None)
    async def chat_completions(request: Request) -> JSONResponse:
        try:
            if not is_json_media_type(request.headers.get("content-type")):
                shown = str(request.headers.get("content-type"))[:80]
                return error(
                    415, f"the body must be JSON (Content-Type: application/json), not {shown!r}",
                    None, "unsupported_media_type",
                )  # fmt: skip
            raw = await read_body(request)
            if isinstance(raw, JSONResponse):
                return raw
            try:
                body = json.loads(raw)
            except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError
                return error(400, "the request body is not valid JSON", None, "invalid_json")
            if is_parser_request(body):  # a description-parser request: text in, JSON out
                return await run_in_threadpool(parser_reply, body, answer_parser_request)
            if is_family_request(body):  # a family proposal: the deterministic stand-in
                return await run_in_threadpool(parser_reply, body, answer_family_request)
            try:
                vlm_request = await run_in_threadpool(parse_chat_request, body)
            except RequestError as exc:
                return error(400, exc.message, exc.param, exc.code)
            requested = body.get("model")
            if requested != name:  # as GET /v1/models/{id} answers: one model is served here
                shown = str(requested)[:80]
                return error(404, f"model {shown!r} not found", "model", "model_not_found")
            if provider is not None:
                wait = provider.admit()
                if wait is not None:
                    return error(
                        429,
                        "rate limit reached for requests per minute; retry later",
                        None,
                        "rate_limit_exceeded",
                        headers=provider.retry_headers(wait),
                    )
                await asyncio.sleep(provider.delay())
            injected: Fault | None = None
            if fault is not None:
                out = fault(body)
                injected = Fault(text=out) if isinstance(out, str) else out
            if injected is not None and injected.delay_s > 0:
                await asyncio.sleep(injected.delay_s)
            if injected is not None and injected.status is not None:
                headers = dict(injected.headers)
                if injected.retry_after is not None:
                    headers["Retry-After"] = f"{injected.retry_after:g}"
                return error(
                    injected.status, f"injected fault: HTTP {injected.status}", headers=headers
                )
            try:
                response = await run_in_threadpool(served.complete, vlm_request)
            except VlmsearchError as exc:
                return error(400, " ".join(str(exc).split())[:500], None, type(exc).__name__)
            return JSONResponse(completion_body(response, vlm_request, model=name, fault=injected))
        except Exception as exc:
            # Whatever went wrong, answer JSON and keep serving.
            return error(500, f"internal server error ({type(exc).__name__})")

    return app


# -- running an app in a background thread -------------------------------------------------


def set_nodelay(sock: socket.socket) -> None:
    """Disable Nagle on a listening socket (accepted connections inherit it on Linux).

    uvicorn writes a response's head and body separately; with Nagle on, the body
    waits for the client's delayed ACK, ~40 ms per request on loopback.
    """
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class ServerThread:
    """Serve an ASGI app with uvicorn on `host` in a daemon thread (tests, notebooks).

    `port=0` picks a free port; the socket is bound before the thread starts,
    so `base_url` is valid on return from `start()`, which waits (bounded by
    `startup_timeout`) until uvicorn accepts connections. Use as a context
    manager; `stop()` sets `should_exit` and joins the thread.
    """

    def __init__(
        self,
        app: Any,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        startup_timeout: float = 10.0,
        log_level: str = "warning",
    ) -> None:
        self.app = app
        self.host = host
        self.port = port
        self.startup_timeout = startup_timeout
        self.log_level = log_level
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None

    @property
    def base_url(self) -> str:
        """The OpenAI-style base URL, `http://host:port/v1`."""
        return f"http://{self.host}:{self.port}/v1"

    def start(self) -> ServerThread:
        import uvicorn

        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        set_nodelay(sock)
        sock.bind((self.host, self.port))
        self.port = sock.getsockname()[1]
        self._sock = sock
        config = uvicorn.Config(
            self.app,
            log_level=self.log_level,
            log_config=None,  # leave the host application's logging alone
            access_log=False,
            lifespan="off",
            timeout_graceful_shutdown=1,  # stop() does not wait out a slow handler
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, daemon=True, name="vlm-server"
        )
        self._thread.start()
        deadline = time.monotonic() + self.startup_timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise ConfigError(f"server on {self.host}:{self.port} did not start")
            time.sleep(0.01)
        return self

    def stop(self, timeout: float = 5.0) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)
        if self._sock is not None:
            self._sock.close()
        self._server = self._thread = self._sock = None

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
