"""The OpenAI backend waits as long as a server asks (Retry-After in seconds or as an HTTP
date, never cut short) and obeys x-should-retry; over real HTTP to a 127.0.0.1 server."""

from __future__ import annotations

import email.utils
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("openai")
pytest.importorskip("uvicorn")

from vlmsearch.vlm.base import (
    BackendError,
    Capabilities,
    Choice,
    SamplingParams,
    Usage,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.client.openai_backend import OpenAIBackend
from vlmsearch.vlm.client.openai_wire import retry_after, should_retry
from vlmsearch.vlm.serve.server import Fault, ServerThread, create_app


class Echo:
    name = "echo"
    model = "echo-vlm"
    capabilities = Capabilities(json_schema=True)

    def complete(self, request: VLMRequest) -> VLMResponse:
        return VLMResponse((Choice("{}"),), model=self.model, usage=Usage(1, 1))


class FirstCalls:
    """Answer `fault` to the first `times` requests, then pass; remember when each came."""

    def __init__(self, fault: Fault, times: int = 1) -> None:
        self.fault, self.times = fault, times
        self.when: list[float] = []
        self._lock = threading.Lock()

    def __call__(self, body: dict[str, Any]) -> Fault | None:
        with self._lock:
            self.when.append(time.monotonic())
            return self.fault if len(self.when) <= self.times else None


@pytest.fixture
def serve() -> Iterator[Callable[[FirstCalls], str]]:
    started: list[ServerThread] = []

    def start(hook: FirstCalls) -> str:
        srv = ServerThread(create_app(Echo(), fault=hook)).start()
        started.append(srv)
        return srv.base_url

    yield start
    for srv in started:
        srv.stop()


def request() -> VLMRequest:
    image = np.zeros((8, 8, 3), dtype=np.uint8)
    return VLMRequest(image=image, attributes=(), interface="", prompt="p",
                      sampling=SamplingParams())  # fmt: skip


def backend(url: str, **kw: Any) -> OpenAIBackend:
    # backoff_base tiny: any wait we measure comes from the server's header, not our backoff
    return OpenAIBackend("echo-vlm", base_url=url, backoff_base=0.001, **kw)


def test_retry_after_seconds_is_waited_out_in_full(serve: Callable[[FirstCalls], str]) -> None:
    hook = FirstCalls(Fault(status=503, retry_after=0.6))
    backend(serve(hook)).complete(request())
    assert len(hook.when) == 2
    assert hook.when[1] - hook.when[0] >= 0.6  # not the ~1 ms our own backoff would take


def test_retry_after_http_date_is_honoured(serve: Callable[[FirstCalls], str]) -> None:
    when = email.utils.formatdate(time.time() + 2.0, usegmt=True)  # whole seconds: 1 to 2 s
    hook = FirstCalls(Fault(status=429, headers=(("Retry-After", when),)))
    backend(serve(hook)).complete(request())
    assert len(hook.when) == 2
    assert hook.when[1] - hook.when[0] >= 0.9


def test_retry_after_beyond_the_limit_fails_at_once(serve: Callable[[FirstCalls], str]) -> None:
    hook = FirstCalls(Fault(status=429, retry_after=3600), times=10)
    t0 = time.monotonic()
    with pytest.raises(BackendError, match=r"retry after 3600 s.*max_retry_after=60") as info:
        backend(serve(hook), max_retry_after=60).complete(request())
    assert time.monotonic() - t0 < 5.0 and len(hook.when) == 1
    assert "\n" not in str(info.value)


def test_x_should_retry_false_stops_a_retryable_status(serve: Callable[[FirstCalls], str]) -> None:
    hook = FirstCalls(Fault(status=503, headers=(("x-should-retry", "false"),)), times=10)
    with pytest.raises(BackendError, match="refused: HTTP 503"):
        backend(serve(hook), max_retries=4).complete(request())
    assert len(hook.when) == 1


def test_x_should_retry_true_retries_a_client_error(serve: Callable[[FirstCalls], str]) -> None:
    hook = FirstCalls(Fault(status=409, headers=(("x-should-retry", "true"),)), times=2)
    resp = backend(serve(hook), max_retries=4).complete(request())
    assert resp.choices[0].text == "{}" and len(hook.when) == 3


def test_header_parsing() -> None:
    class Response:
        def __init__(self, headers: dict[str, str]) -> None:
            self.headers = headers

    class Exc:
        def __init__(self, **headers: str) -> None:
            self.response = Response({k.replace("_", "-"): v for k, v in headers.items()})

    now = 1_700_000_000.0
    date = email.utils.formatdate(now + 42, usegmt=True)
    assert retry_after(Exc(retry_after=date), now=now) == pytest.approx(42.0)
    assert retry_after(Exc(retry_after="120")) == 120.0  # above the old 30 s cap: kept
    assert retry_after(Exc(retry_after_ms="1500", retry_after="9")) == pytest.approx(1.5)
    assert retry_after(Exc(retry_after="-3")) is None
    assert retry_after(Exc(retry_after="Mon, 99 Foo 2015")) is None
    assert retry_after(Exc()) is None
    assert should_retry(Exc(x_should_retry="true")) is True
    assert should_retry(Exc(x_should_retry="FALSE")) is False
    assert should_retry(Exc(x_should_retry="maybe")) is None and should_retry(Exc()) is None
