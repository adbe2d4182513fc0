"""OpenAI backend over real HTTP with the real `openai` client: parameters, retries,
timeouts, accounting, secrets, and all six interfaces against the embedded VLM.

Network only to uvicorn servers this module starts on 127.0.0.1.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import pickle
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlmsearch.vlm import (
    AllZeroError,
    CachedBackend,
    EmbeddedVLM,
    InvalidScoreError,
    MalformedAnswerError,
    NotJSONError,
    ProbabilitySumError,
    RefusalError,
    SchemaError,
    TruncatedError,
    UnknownValueError,
    interface_names,
    make_backend,
    query_vlm,
)
from vlmsearch.vlm.base import (
    AttributeQuery,
    Backend,
    BackendError,
    Capabilities,
    CapabilityError,
    Choice,
    SamplingParams,
    TokenLogprob,
    Usage,
    VLMRequest,
    VLMResponse,
    decode_png,
    is_local,
)
from vlmsearch.vlm.client.openai_backend import (
    NO_KEY_PLACEHOLDER,
    OPENAI_CAPABILITIES,
    OpenAIBackend,
)
from vlmsearch.vlm.client.usage import UsageMeter
from vlmsearch.vlm.pricing import DEFAULT_PRICES, Pricing, price_for
from vlmsearch.vlm.serve.server import Fault, FaultHook, ServerThread, create_app
from vlmsearch.world import degrade, get_vocabulary, render

SECRET = "sk-test-SECRET123"
IMAGE = np.random.default_rng(1).integers(0, 256, (16, 16, 3), dtype=np.uint8)
ATTRS = tuple(AttributeQuery(f.name, f.values) for f in get_vocabulary("paper"))


def _views() -> list[np.ndarray]:
    """A sharp, a mid-blur and a heavy-blur view of one object (world-rendered)."""
    rng = np.random.default_rng(7)
    obj = {f.name: f.values[i % f.k] for i, f in enumerate(get_vocabulary("paper"))}
    return [degrade(render(obj, rng), blur, rng) for blur in (0.0, 0.5, 0.95)]


IMAGES = _views()


class EchoBackend:
    """Answers '{"seed": S}' per sample and remembers each request (and its headers via hook)."""

    name = "echo"
    model = "echo-vlm"
    capabilities = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)

    def __init__(self) -> None:
        self.requests: list[VLMRequest] = []
        self._lock = threading.Lock()

    def complete(self, request: VLMRequest) -> VLMResponse:
        with self._lock:
            self.requests.append(request)
        lp = (TokenLogprob("A", -0.5, (("A", -0.5), ("B", -1.0))),)
        choices = tuple(
            Choice(text=f'{{"seed": {request.sampling.seed}}}', logprobs=lp)
            for _ in range(request.sampling.n)
        )
        return VLMResponse(choices=choices, model=self.model, usage=Usage(1000, 10))


def simple_request(**sampling: Any) -> VLMRequest:
    return VLMRequest(
        image=IMAGE,
        attributes=(),
        interface="direct-score",
        prompt="score it",
        system_prompt="sys",
        json_schema={"type": "object"},
        sampling=SamplingParams(**sampling),
    )


class Counter:
    """A fault hook that answers `fault` for the first `times` calls, then passes."""

    def __init__(self, fault: Fault | str | None = None, times: int = 0) -> None:
        self.fault, self.times, self.calls = fault, times, 0
        self._lock = threading.Lock()

    def __call__(self, body: dict[str, Any]) -> Fault | str | None:
        with self._lock:
            self.calls += 1
            return self.fault if self.calls <= self.times else None


@pytest.fixture
def serve() -> Iterator[Callable[..., ServerThread]]:
    """Start servers on demand; all stopped at teardown."""
    started: list[ServerThread] = []

    def start(backend: Backend | None = None, fault: FaultHook | None = None) -> ServerThread:
        srv = ServerThread(create_app(backend or EchoBackend(), fault=fault)).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.stop()


# -- parameters -------------------------------------------------------------------------


def test_build_params_for_openai(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    backend = OpenAIBackend("gpt-4o-mini", image_detail="low")
    assert backend.capabilities == replace(OPENAI_CAPABILITIES, pricing=Pricing(0.15, 0.60))
    params = backend.build_params(
        simple_request(n=5, temperature=1.0, logprobs=True, top_logprobs=4, seed=3), n=5, seed=3
    )
    assert params["model"] == "gpt-4o-mini"
    assert params["messages"][0] == {"role": "system", "content": "sys"}
    text, image = params["messages"][1]["content"]
    assert text == {"type": "text", "text": "score it"}
    prefix = "data:image/png;base64,"
    assert image["image_url"]["url"].startswith(prefix) and image["image_url"]["detail"] == "low"
    png = base64.b64decode(image["image_url"]["url"][len(prefix) :])
    np.testing.assert_array_equal(decode_png(png), IMAGE)
    assert params["response_format"] == {
        "type": "json_schema",
        "json_schema": {"name": "direct-score", "schema": {"type": "object"}, "strict": True},
    }
    assert params["n"] == 5 and params["seed"] == 3 and params["temperature"] == 1.0
    assert params["logprobs"] is True and params["top_logprobs"] == 4
    assert params["max_completion_tokens"] == 400 and "max_tokens" not in params
    assert SECRET not in repr(params)


def test_build_params_minimal_for_local_server() -> None:
    backend = OpenAIBackend("llava", base_url="http://127.0.0.1:1/v1/")
    assert backend.base_url == "http://127.0.0.1:1/v1"
    req = VLMRequest(image=IMAGE, attributes=(), interface="", prompt="p")
    params = backend.build_params(req, n=1, seed=None)
    assert [m["role"] for m in params["messages"]] == ["user"]  # no empty system message
    assert params["max_tokens"] == 400 and "max_completion_tokens" not in params
    for absent in ("n", "seed", "logprobs", "top_logprobs", "response_format"):
        assert absent not in params
    no_schema = OpenAIBackend("x", base_url="http://127.0.0.1:1/v1", capabilities=Capabilities())
    assert "response_format" not in no_schema.build_params(simple_request(), n=1, seed=None)


def test_key_comes_from_environment_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(BackendError, match="OPENAI_API_KEY"):
        OpenAIBackend("gpt-4o-mini")
    local = OpenAIBackend("m", base_url="http://127.0.0.1:1/v1")
    assert local._client.api_key == NO_KEY_PLACEHOLDER
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    assert OpenAIBackend("m", base_url="http://127.0.0.1:1/v1")._client.api_key == SECRET
    # OPENAI_BASE_URL is honoured as the openai client honours it: base_url=None goes
    # there (with the key: the user pointed it there), an explicit base_url wins
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.2:9/v1/")
    redirected = OpenAIBackend("gpt-4o-mini")
    assert redirected.base_url == "http://127.0.0.2:9/v1"
    assert str(redirected._client.base_url).startswith("http://127.0.0.2:9/v1")
    assert redirected._client.api_key == SECRET
    explicit = OpenAIBackend("m", base_url="http://127.0.0.1:1/v1")
    assert str(explicit._client.base_url).startswith("http://127.0.0.1:1/v1")
    monkeypatch.setenv("OPENAI_BASE_URL", "  ")  # empty: unset, the official API
    official = OpenAIBackend("gpt-4o-mini")
    assert str(official._client.base_url).startswith("https://api.openai.com/v1")
    assert official.build_params(simple_request(), n=1, seed=None).get("max_completion_tokens")
    # a local server that wants its own key reads it from another variable
    monkeypatch.setenv("VLLM_API_KEY", "local-key")
    own = OpenAIBackend("m", base_url="http://127.0.0.1:1/v1", api_key_env="VLLM_API_KEY")
    assert own._client.api_key == "local-key"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"model": ""},
        {"timeout": 0},
        {"timeout": math.inf},
        {"max_retries": -1},
        {"backoff_base": -1.0},
        {"image_detail": "ultra"},
    ],
)
def test_bad_configuration(kwargs: dict[str, Any]) -> None:
    args = {"model": "m", "base_url": "http://127.0.0.1:1/v1", **kwargs}
    with pytest.raises(BackendError):
        OpenAIBackend(**args)


def test_capability_errors() -> None:
    backend = OpenAIBackend(
        "m",
        base_url="http://127.0.0.1:1/v1",
        capabilities=Capabilities(logprobs=True, max_top_logprobs=5),
    )
    with pytest.raises(CapabilityError):
        backend.complete(simple_request(logprobs=True, top_logprobs=6))
    no_lp = OpenAIBackend("m", base_url="http://127.0.0.1:1/v1", capabilities=Capabilities())
    with pytest.raises(CapabilityError):
        no_lp.complete(simple_request(logprobs=True))
    assert no_lp.meter.snapshot().attempts == 0  # failed before any network


def test_round_trip_and_accounting(serve: Callable[..., ServerThread]) -> None:
    srv = serve()
    backend = OpenAIBackend(
        "echo-vlm", base_url=srv.base_url, price_per_1m_input=1.0, price_per_1m_output=2.0
    )
    resp = backend.complete(simple_request(n=3, logprobs=True, top_logprobs=2, seed=9))
    assert [c.text for c in resp.choices] == ['{"seed": 9}'] * 3
    assert resp.choices[0].logprobs == (TokenLogprob("A", -0.5, (("A", -0.5), ("B", -1.0))),)
    assert resp.usage == Usage(1000, 10) and resp.model == "echo-vlm" and not resp.cached
    backend.complete(simple_request())
    snap = backend.meter.snapshot()
    assert (snap.requests, snap.attempts, snap.retries, snap.failures) == (2, 2, 0, 0)
    assert (snap.prompt_tokens, snap.completion_tokens) == (2000, 20)
    assert snap.cost_usd == pytest.approx((2000 * 1.0 + 20 * 2.0) / 1e6)


def test_n_by_repeated_calls_without_n_capability(serve: Callable[..., ServerThread]) -> None:
    echo = EchoBackend()
    srv = serve(echo)
    caps = Capabilities(json_schema=True)
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, capabilities=caps)
    resp = backend.complete(simple_request(n=4, temperature=1.0, seed=100))
    assert [c.text for c in resp.choices] == [f'{{"seed": {100 + i}}}' for i in range(4)]
    assert [r.sampling.n for r in echo.requests] == [1, 1, 1, 1]
    assert resp.usage == Usage(4000, 40)
    assert backend.meter.snapshot().requests == 4


def test_prices_and_estimate(monkeypatch: pytest.MonkeyPatch) -> None:
    assert price_for("gpt-4o-mini") == Pricing(0.15, 0.60)
    assert price_for("gpt-4o-mini-2024-07-18") == Pricing(0.15, 0.60)
    assert price_for("gpt-4o-2024-08-06") == DEFAULT_PRICES["gpt-4o"]
    assert price_for("llava:13b") is None
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    mini = OpenAIBackend("gpt-4o-mini")
    # 1000 calls of 3000 prompt + 100 completion tokens: 3e6*0.15/1e6 + 1e5*0.6/1e6
    assert mini.estimate_cost(1000, 3000, 100) == pytest.approx(0.45 + 0.06)
    local = OpenAIBackend("llava", base_url="http://127.0.0.1:1/v1")
    assert local.estimate_cost(10, 10, 10) is None and local.meter.snapshot().cost_usd is None
    override = OpenAIBackend("gpt-4o-mini", price_per_1m_output=1.0)
    assert override.pricing == Pricing(0.15, 1.0)


def test_pricing_is_a_declared_capability(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    mini = OpenAIBackend("gpt-4o-mini-2024-07-18")
    assert mini.capabilities.pricing == Pricing(0.15, 0.60) == mini.pricing
    assert not is_local(mini) and not mini.capabilities.local
    local = OpenAIBackend("llava", base_url="http://127.0.0.1:1/v1")
    assert local.capabilities.pricing is None  # unknown, not free
    # a price declared with the capabilities is metered; explicit prices override it
    own = Capabilities(json_schema=True, pricing=Pricing(1.0, 2.0))
    served = OpenAIBackend("llava", base_url="http://127.0.0.1:1/v1", capabilities=own)
    assert served.pricing == Pricing(1.0, 2.0) and served.estimate_cost(1, 1_000_000, 0) == 1.0
    both = OpenAIBackend(
        "llava", base_url="http://127.0.0.1:1/v1", capabilities=own, price_per_1m_input=3.0
    )
    assert both.capabilities.pricing == Pricing(3.0, 2.0)
    # the prices moved to vlm.pricing; the old import path still works
    from vlmsearch.vlm import pricing

    assert price_for is pricing.price_for and Pricing is pricing.Pricing
    assert DEFAULT_PRICES is pricing.DEFAULT_PRICES
    with pytest.raises(BackendError):
        mini.estimate_cost(-1, 0, 0)


def test_usage_meter_is_thread_safe() -> None:
    meter = UsageMeter(Pricing(1.0, 1.0))

    def work() -> None:
        for _ in range(2000):
            meter.record_attempt()
            meter.record(Usage(1, 2))

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    snap = meter.snapshot()
    assert (snap.requests, snap.attempts, snap.retries) == (16000, 16000, 0)
    assert (snap.prompt_tokens, snap.completion_tokens) == (16000, 32000)
    meter.reset()
    assert meter.snapshot().requests == 0


def test_backend_pickles_without_client(serve: Callable[..., ServerThread]) -> None:
    srv = serve()
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url)
    copy = pickle.loads(pickle.dumps(backend))
    assert copy.complete(simple_request()).choices[0].text == '{"seed": None}'


# -- retries and timeouts ---------------------------------------------------------------


@pytest.mark.parametrize("status", [429, 500, 503])
def test_retries_with_backoff_then_success(serve: Callable[..., ServerThread], status: int) -> None:
    hook = Counter(Fault(status=status), times=3)
    srv = serve(fault=hook)
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, max_retries=4, backoff_base=0.02)
    t0 = time.perf_counter()
    resp = backend.complete(simple_request())
    elapsed = time.perf_counter() - t0
    assert resp.choices[0].text == '{"seed": None}'
    assert hook.calls == 4
    snap = backend.meter.snapshot()
    assert (snap.attempts, snap.retries, snap.requests, snap.failures) == (4, 3, 1, 0)
    # jitter keeps each sleep in [0.5, 1] x 0.02 * 2**k: at least 0.5*0.02*(1+2+4)
    assert elapsed >= 0.5 * 0.02 * 7


def test_retries_exhausted(serve: Callable[..., ServerThread]) -> None:
    hook = Counter(Fault(status=503), times=100)
    srv = serve(fault=hook)
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, max_retries=2, backoff_base=0.01)
    with pytest.raises(BackendError, match=r"failed after 3 attempt\(s\): HTTP 503") as info:
        backend.complete(simple_request())
    assert "\n" not in str(info.value)
    assert hook.calls == 3
    snap = backend.meter.snapshot()
    assert (snap.attempts, snap.failures, snap.requests) == (3, 1, 0)


def test_retry_after_is_honoured(serve: Callable[..., ServerThread]) -> None:
    srv = serve(fault=Counter(Fault(status=429, retry_after=0.3), times=1))
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, backoff_base=0.0)
    t0 = time.perf_counter()
    backend.complete(simple_request())
    assert time.perf_counter() - t0 >= 0.3


@pytest.mark.parametrize("status", [400, 401, 404, 413, 422])
def test_client_errors_fail_immediately(serve: Callable[..., ServerThread], status: int) -> None:
    hook = Counter(Fault(status=status), times=100)
    srv = serve(fault=hook)
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, max_retries=4, backoff_base=0.5)
    with pytest.raises(BackendError, match=f"HTTP {status}"):
        backend.complete(simple_request())
    assert hook.calls == 1 and backend.meter.snapshot().attempts == 1


def test_server_400_reaches_caller_as_one_line(serve: Callable[..., ServerThread]) -> None:
    srv = serve()
    backend = OpenAIBackend("echo-vlm", base_url=srv.base_url)
    bad = VLMRequest(image=IMAGE, attributes=(), interface="", prompt="p",
                     sampling=SamplingParams(temperature=9.0))  # fmt: skip
    with pytest.raises(BackendError, match="temperature") as info:
        backend.complete(bad)
    assert "\n" not in str(info.value)


def test_timeout_against_slow_endpoint(serve: Callable[..., ServerThread]) -> None:
    hook = Counter(Fault(delay_s=3.0), times=100)
    srv = serve(fault=hook)
    backend = OpenAIBackend(
        "echo-vlm", base_url=srv.base_url, timeout=0.2, max_retries=1, backoff_base=0.01
    )
    t0 = time.perf_counter()
    with pytest.raises(BackendError, match="timed out"):
        backend.complete(simple_request())
    assert time.perf_counter() - t0 < 2.0  # two 0.2 s attempts, not the 3 s answer
    assert backend.meter.snapshot().attempts == 2


def test_retry_after_headers() -> None:
    from vlmsearch.vlm.client.openai_backend import _retry_after

    class Resp:
        def __init__(self, headers: dict[str, str]) -> None:
            self.headers = headers

    class Exc:
        def __init__(self, headers: dict[str, str]) -> None:
            self.response = Resp(headers)

    assert _retry_after(Exc({"retry-after-ms": "250"})) == pytest.approx(0.25)
    assert _retry_after(Exc({"retry-after": "2"})) == 2.0
    assert _retry_after(Exc({"retry-after": "Wed, 21 Oct 2015 07:28:00 GMT"})) == 0.0  # past
    assert _retry_after(Exc({"retry-after": "soon"})) is None
    assert _retry_after(Exc({})) is None


@pytest.mark.parametrize(
    ("body", "media_type"),
    [('{"unexpected": true}', "application/json"), ("<html>proxy error</html>", "text/html")],
)
def test_unreadable_200_is_backend_error(body: str, media_type: str) -> None:
    from fastapi import FastAPI
    from fastapi.responses import Response

    app = FastAPI()

    @app.post("/v1/chat/completions")
    async def answer() -> Response:
        return Response(body, media_type=media_type)

    with ServerThread(app) as srv:
        backend = OpenAIBackend("m", base_url=srv.base_url, max_retries=3)
        with pytest.raises(BackendError, match="unreadable completion"):
            backend.complete(simple_request())
    assert backend.meter.snapshot().attempts == 1


def test_connection_refused_is_retried_then_backend_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again before use: nothing listens
    backend = OpenAIBackend(
        "m", base_url=f"http://127.0.0.1:{port}/v1", max_retries=2, backoff_base=0.01
    )
    with pytest.raises(BackendError, match="connection error"):
        backend.complete(simple_request())
    assert backend.meter.snapshot().attempts == 3


# -- secrets ----------------------------------------------------------------------------


def test_api_key_never_leaks(
    embedded_server: ServerThread,
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    seen_auth: list[str] = []

    class HeaderSpy:
        """ASGI wrapper recording the Authorization header the server receives."""

        def __init__(self, app: Any) -> None:
            self.app = app

        async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
            if scope["type"] == "http":
                seen_auth.extend(v.decode() for k, v in scope["headers"] if k == b"authorization")
            await self.app(scope, receive, send)

    caplog.set_level(logging.DEBUG)
    hook = Counter(Fault(status=503), times=2)
    with ServerThread(HeaderSpy(create_app(EchoBackend(), fault=hook))) as srv:
        backend = OpenAIBackend("echo-vlm", base_url=srv.base_url, backoff_base=0.01)
        resp = backend.complete(simple_request(logprobs=True, top_logprobs=1))
        failing = OpenAIBackend("echo-vlm", base_url=srv.base_url, max_retries=0)
        hook.times = 10**6
        with pytest.raises(BackendError) as info:
            failing.complete(simple_request())
        refused = OpenAIBackend("echo-vlm", base_url=srv.base_url)
        hook.fault = Fault(status=401)
        with pytest.raises(BackendError) as info401:
            refused.complete(simple_request())
    assert seen_auth and all(a == f"Bearer {SECRET}" for a in seen_auth)  # the key is used ...

    # ... and nowhere else: a cached study query writes its SQLite file too.
    cached = CachedBackend(
        OpenAIBackend("embedded-pixel-v2", base_url=embedded_server.base_url),
        tmp_path / "cache.sqlite",
    )
    result = query_vlm(cached, "verbal-topk", IMAGES[0], ATTRS, seed=0)
    assert result.ok
    (tmp_path / "response.txt").write_text(repr(resp) + repr(result))
    (tmp_path / "backend.pkl").write_bytes(pickle.dumps(backend))
    out = capsys.readouterr()
    texts = [
        repr(backend),
        str(backend),
        repr(backend.meter),
        repr(backend.meter.snapshot()),
        repr(resp),
        str(info.value),
        repr(info.value),
        str(info401.value),
        repr(cached),
        repr(result),
        caplog.text,
        out.out,
        out.err,
        repr(backend.build_params(simple_request(), n=1, seed=None)),
    ]
    for text in texts:
        assert "SECRET123" not in text
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert any(p.name == "cache.sqlite" for p in files)
    for path in files:
        assert b"SECRET123" not in path.read_bytes(), path


# -- end to end: the six interfaces through the real client -----------------------------


class WithCapabilities:
    """A backend seen with other capabilities (what an Ollama-like server offers)."""

    def __init__(self, inner: Backend, capabilities: Capabilities) -> None:
        self.inner, self.capabilities = inner, capabilities
        self.name, self.model = inner.name, inner.model

    def complete(self, request: VLMRequest) -> VLMResponse:
        return self.inner.complete(request)


class FaultSwitch:
    """A fault hook whose answer the test sets."""

    def __init__(self) -> None:
        self.current: Fault | str | None = None

    def __call__(self, body: dict[str, Any]) -> Fault | str | None:
        return self.current


@pytest.fixture(scope="module")
def embedded_server() -> Iterator[ServerThread]:
    with ServerThread(create_app(EmbeddedVLM())) as srv:
        yield srv


@pytest.fixture(scope="module")
def fault_switch() -> FaultSwitch:
    return FaultSwitch()


@pytest.fixture(scope="module")
def fault_server(fault_switch: FaultSwitch) -> Iterator[ServerThread]:
    with ServerThread(create_app(EmbeddedVLM(), fault=fault_switch)) as srv:
        yield srv


@pytest.mark.parametrize("interface", interface_names())
def test_six_interfaces_match_in_process(embedded_server: ServerThread, interface: str) -> None:
    """Same image, attributes and seed: HTTP + openai client == in-process EmbeddedVLM."""
    remote = OpenAIBackend("embedded-pixel-v2", base_url=embedded_server.base_url)
    local = EmbeddedVLM()
    if interface == "token-logprob":  # the same letters both ways (permuted: test_client_*)
        interface = "token-logprob:permute=false"
    for i, image in enumerate(IMAGES):
        a = query_vlm(local, interface, image, ATTRS, seed=100 + i)
        b = query_vlm(remote, interface, image, ATTRS, seed=100 + i)
        assert a.ok and b.ok, (a.error, b.error)
        assert a.raw == b.raw
        assert a.n_requests == b.n_requests
        assert a.distributions is not None and b.distributions is not None
        assert set(a.distributions) == {q.name for q in ATTRS} == set(b.distributions)
        for name, q in a.distributions.items():
            np.testing.assert_allclose(b.distributions[name], q, rtol=0, atol=1e-12)
    snap = remote.meter.snapshot()
    assert snap.requests == sum(1 for _ in IMAGES) * a.n_requests
    assert snap.prompt_tokens > 0 and snap.completion_tokens > 0 and snap.retries == 0


def test_ollama_like_capabilities(embedded_server: ServerThread) -> None:
    """Without n and logprobs: sampling by repeated calls, token-logprob refused up front."""
    caps = Capabilities(json_schema=True)
    remote = OpenAIBackend(
        "embedded-pixel-v2", base_url=embedded_server.base_url, capabilities=caps
    )
    local = WithCapabilities(EmbeddedVLM(), caps)
    a = query_vlm(local, "sampling", IMAGES[1], ATTRS, seed=5)
    b = query_vlm(remote, "sampling", IMAGES[1], ATTRS, seed=5)
    assert a.n_requests == b.n_requests > 1 and a.raw == b.raw
    assert a.distributions is not None and b.distributions is not None
    for name, q in a.distributions.items():
        np.testing.assert_allclose(b.distributions[name], q, rtol=0, atol=1e-12)
    with pytest.raises(CapabilityError):
        query_vlm(remote, "token-logprob", IMAGES[1], ATTRS, seed=5)


def test_make_backend_openai_against_local_server(embedded_server: ServerThread) -> None:
    backend = make_backend("openai", model="embedded-pixel-v2", base_url=embedded_server.base_url)
    assert isinstance(backend, OpenAIBackend)
    assert query_vlm(backend, "direct-probability", IMAGES[0], ATTRS, seed=0).ok


def _per_attribute(entry: Callable[[tuple[str, ...]], Any]) -> str:
    return json.dumps({q.name: entry(q.values) for q in ATTRS})


def _fault_cases() -> list[tuple[str, str, Fault | str, type[MalformedAnswerError]]]:
    return [
        ("not json", "direct-score", "Sure! The object is red.", NotJSONError),
        ("wrong schema", "direct-probability", '{"answer": "red"}', SchemaError),
        (
            "wrong type",
            "direct-score",
            _per_attribute(lambda vs: {v: "high" for v in vs}),
            SchemaError,
        ),
        (
            "unknown value",
            "verbal-top1",
            _per_attribute(lambda vs: {"answer": "mauve", "confidence": 0.9}),
            UnknownValueError,
        ),
        (
            "negative score",
            "direct-score",
            _per_attribute(lambda vs: {v: -3 if i == 0 else 5 for i, v in enumerate(vs)}),
            InvalidScoreError,
        ),
        (
            "NaN score",
            "direct-score",
            _per_attribute(lambda vs: {v: 5 for v in vs}).replace("5", "NaN", 1),
            InvalidScoreError,
        ),
        (
            "all-zero scores",
            "direct-score",
            _per_attribute(lambda vs: {v: 0 for v in vs}),
            AllZeroError,
        ),
        (
            "probabilities sum to 3",
            "direct-probability",
            _per_attribute(lambda vs: {v: 3.0 / len(vs) for v in vs}),
            ProbabilitySumError,
        ),
        (
            "refusal field",
            "verbal-topk",
            Fault(refusal="I'm sorry, I can't help with that."),
            RefusalError,
        ),
        ("refusal text", "direct-probability", "I'm sorry, but I cannot do that.", RefusalError),
        (
            "truncated by length",
            "direct-score",
            Fault(text='{"color": {"red": 10, "bl', finish_reason="length"),
            TruncatedError,
        ),
        ("truncated JSON", "verbal-top1", '{"color": {"answer": "red", "conf', TruncatedError),
        ("no logprobs", "token-logprob", "A", SchemaError),
        ("sampling all bad", "sampling", "not json at all", NotJSONError),
    ]


@pytest.mark.parametrize(
    ("case", "interface", "fault", "error"),
    _fault_cases(),
    ids=[c[0] for c in _fault_cases()],
)
def test_malformed_answers_become_typed_errors(
    fault_server: ServerThread,
    fault_switch: FaultSwitch,
    case: str,
    interface: str,
    fault: Fault | str,
    error: type[MalformedAnswerError],
) -> None:
    backend = OpenAIBackend("embedded-pixel-v2", base_url=fault_server.base_url, max_retries=0)
    fault_switch.current = fault
    try:
        result = query_vlm(backend, interface, IMAGES[0], ATTRS, seed=1)
    finally:
        fault_switch.current = None
    assert not result.ok and result.distributions is None
    assert type(result.error) is error, (case, result.error)
    expected_raw = (fault.refusal or fault.text) if isinstance(fault, Fault) else fault
    assert result.error is not None and result.error.raw == expected_raw
    # the same server answers normally once the fault is gone
    assert query_vlm(backend, interface, IMAGES[0], ATTRS, seed=1).ok
