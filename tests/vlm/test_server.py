"""OpenAI-compatible server: request rebuilding, response shape, robustness, CLI guard.

Network only to a uvicorn server this module starts on 127.0.0.1.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image

from vlmsearch.cli import main
from vlmsearch.cli.serve import is_loopback
from vlmsearch.vlm.base import (
    Capabilities,
    Choice,
    SamplingParams,
    TokenLogprob,
    Usage,
    VLMRequest,
    VLMResponse,
    encode_png,
)
from vlmsearch.vlm.client.openai_backend import OpenAIBackend
from vlmsearch.vlm.serve.request_body import parse_chat_request
from vlmsearch.vlm.serve.server import Fault, ServerThread, create_app

RNG_IMAGE = np.random.default_rng(0).integers(0, 256, (24, 24, 3), dtype=np.uint8)


class RecordingBackend:
    """Answers every request with a fixed JSON text and records what it was asked."""

    name = "recording"
    model = "recording-vlm"
    capabilities = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)

    def __init__(self) -> None:
        self.requests: list[VLMRequest] = []
        self.raise_next: BaseException | None = None
        self._lock = threading.Lock()

    def complete(self, request: VLMRequest) -> VLMResponse:
        with self._lock:
            self.requests.append(request)
            exc, self.raise_next = self.raise_next, None
        if exc is not None:
            raise exc
        lp = (
            TokenLogprob("A", -0.25, (("A", -0.25), ("B", -1.75), ("C", -math.inf))),
            TokenLogprob("é", -0.5, (("é", -0.5),)),
        )
        choices = tuple(
            Choice(text=f'{{"i": {i}}}', logprobs=lp, finish_reason="stop")
            for i in range(request.sampling.n)
        )
        return VLMResponse(choices=choices, model=self.model, usage=Usage(11, 3))


def data_url(image: np.ndarray = RNG_IMAGE, fmt: str = "PNG", mime: str = "png") -> str:
    if fmt == "PNG":
        raw = encode_png(image)
    else:
        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format=fmt)
        raw = buf.getvalue()
    return f"data:image/{mime};base64," + base64.b64encode(raw).decode()


def chat_body(**extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "model": "recording-vlm",
        "messages": [
            {"role": "system", "content": "be terse"},
            {
                "role": "user",
                "content": [
                    {"type": "text", "text": "what colour?"},
                    {"type": "image_url", "image_url": {"url": data_url()}},
                ],
            },
        ],
    }
    body.update(extra)
    return body


@pytest.fixture(scope="module")
def recorder() -> RecordingBackend:
    return RecordingBackend()


@pytest.fixture(scope="module")
def server(recorder: RecordingBackend) -> Iterator[ServerThread]:
    app = create_app(recorder, max_body_bytes=256 * 1024)
    with ServerThread(app) as srv:
        yield srv


@pytest.fixture(scope="module")
def http(server: ServerThread) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.base_url, timeout=10.0) as client:
        yield client


def assert_openai_error(resp: httpx.Response, status: int) -> dict[str, Any]:
    assert resp.status_code == status, resp.text
    err = resp.json()["error"]
    assert set(err) == {"message", "type", "param", "code"}
    assert isinstance(err["message"], str) and err["message"]
    assert "\n" not in err["message"]
    return err


# -- endpoints ------------------------------------------------------------------------------


def test_models_endpoint(http: httpx.Client) -> None:
    listing = http.get("/models").json()
    assert listing["object"] == "list"
    assert [m["id"] for m in listing["data"]] == ["recording-vlm"]
    assert http.get("/models/recording-vlm").json()["id"] == "recording-vlm"
    assert_openai_error(http.get("/models/gpt-5"), 404)


def test_model_name_override() -> None:
    app = create_app(RecordingBackend(), model_name="my-vlm")
    with ServerThread(app) as srv, httpx.Client(base_url=srv.base_url) as c:
        assert c.get("/models").json()["data"][0]["id"] == "my-vlm"
        assert c.post("/chat/completions", json=chat_body(model="my-vlm")).json()["model"] == (
            "my-vlm"
        )
        # another model name is not served, on POST as on GET (the backend is not called)
        for path in ("/models/recording-vlm", "/chat/completions"):
            resp = c.post(path, json=chat_body()) if "chat" in path else c.get(path)
            assert_openai_error(resp, 404)
            assert "recording-vlm" in resp.json()["error"]["message"]


def test_completion_shape(http: httpx.Client) -> None:
    resp = http.post("/chat/completions", json=chat_body(n=2, logprobs=True, top_logprobs=2))
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert out["object"] == "chat.completion"
    assert out["id"].startswith("chatcmpl-")
    assert isinstance(out["created"], int)
    assert out["model"] == "recording-vlm"
    assert out["usage"] == {"prompt_tokens": 11, "completion_tokens": 3, "total_tokens": 14}
    assert [c["index"] for c in out["choices"]] == [0, 1]
    first = out["choices"][0]
    assert first["message"] == {"role": "assistant", "content": '{"i": 0}', "refusal": None}
    assert first["finish_reason"] == "stop"
    tokens = first["logprobs"]["content"]
    assert tokens[0]["token"] == "A" and tokens[0]["logprob"] == -0.25
    assert tokens[0]["bytes"] == [65]
    # truncated to top_logprobs=2; -inf never reaches JSON
    assert [t["token"] for t in tokens[0]["top_logprobs"]] == ["A", "B"]
    assert tokens[1]["bytes"] == list("é".encode())
    # without logprobs asked, none are sent
    plain = http.post("/chat/completions", json=chat_body()).json()
    assert plain["choices"][0]["logprobs"] is None


def test_non_finite_logprobs_are_sent_as_openai_floor(http: httpx.Client) -> None:
    out = http.post("/chat/completions", json=chat_body(logprobs=True, top_logprobs=3)).json()
    assert out["choices"][0]["logprobs"]["content"][0]["top_logprobs"][2]["logprob"] == -9999.0


def test_request_rebuilt_exactly_through_openai_client(
    server: ServerThread, recorder: RecordingBackend
) -> None:
    backend = OpenAIBackend(model="recording-vlm", base_url=server.base_url, max_retries=0)
    schema = {
        "type": "object",
        "properties": {"a": {"type": "number"}},
        "required": ["a"],
        "additionalProperties": False,
    }
    sampling = SamplingParams(
        n=3, temperature=0.7, logprobs=True, top_logprobs=5, max_tokens=77, seed=1234
    )
    req = VLMRequest(
        image=RNG_IMAGE,
        attributes=(),
        interface="direct-score",
        prompt="Score each colour.\nAnswer in JSON.",
        system_prompt="You are a careful annotator.",
        json_schema=schema,
        sampling=sampling,
    )
    before = len(recorder.requests)
    resp = backend.complete(req)
    got = recorder.requests[before]
    np.testing.assert_array_equal(got.image, RNG_IMAGE)
    assert got.prompt == req.prompt
    assert got.system_prompt == req.system_prompt
    assert got.json_schema == schema
    assert got.sampling == sampling
    assert got.interface == "" and got.attributes == ()
    assert [c.text for c in resp.choices] == ['{"i": 0}', '{"i": 1}', '{"i": 2}']
    assert resp.choices[0].logprobs is not None
    assert resp.choices[0].logprobs[0].top[:2] == (("A", -0.25), ("B", -1.75))
    assert resp.usage == Usage(11, 3)
    assert resp.model == "recording-vlm"
    assert resp.latency_s > 0


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("just text", "just text"),
        ([{"type": "text", "text": "a"}, {"type": "text", "text": "b"}], "a\nb"),
    ],
)
def test_parse_text_forms(content: Any, expected: str) -> None:
    body = chat_body()
    msgs = [
        {"role": "developer", "content": [{"type": "text", "text": "sys"}]},
        {"role": "user", "content": content},
        {"role": "user", "content": [{"type": "image_url", "image_url": data_url()}]},
    ]
    body["messages"] = msgs
    req = parse_chat_request(body)
    assert req.prompt == expected and req.system_prompt == "sys"
    assert req.sampling == SamplingParams(temperature=1.0)  # OpenAI's default temperature
    assert req.json_schema is None


def test_parse_jpeg_and_max_completion_tokens() -> None:
    body = chat_body(max_completion_tokens=9, max_tokens=3, response_format={"type": "text"})
    body["messages"][1]["content"][1]["image_url"]["url"] = data_url(fmt="JPEG", mime="jpeg")
    req = parse_chat_request(body)
    assert req.image.shape == (24, 24, 3) and req.image.dtype == np.uint8
    assert req.sampling.max_tokens == 9


# -- robustness -----------------------------------------------------------------------------


def _png_b64(w: int, h: int) -> str:
    buf = io.BytesIO()
    Image.new("RGB", (w, h)).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _with_image_url(url: Any) -> dict[str, Any]:
    body = chat_body()
    body["messages"][1]["content"][1] = {"type": "image_url", "image_url": {"url": url}}
    return body


def _bad_bodies() -> list[tuple[str, Any]]:
    two_images = chat_body()
    two_images["messages"][1]["content"].append(
        {"type": "image_url", "image_url": {"url": data_url()}}
    )
    no_image = chat_body()
    no_image["messages"][1]["content"] = "no picture"
    assistant = chat_body()
    assistant["messages"].append({"role": "assistant", "content": "hi"})
    bad_part = chat_body()
    bad_part["messages"][1]["content"].append({"type": "input_audio"})
    bad_text = chat_body()
    bad_text["messages"][1]["content"][0]["text"] = 5
    bad_content = chat_body()
    bad_content["messages"][1]["content"] = 42
    return [
        ("array body", [1, 2]),
        ("no model", {k: v for k, v in chat_body().items() if k != "model"}),
        ("model not str", chat_body(model=3)),
        ("no messages", chat_body(messages=[])),
        ("messages not list", chat_body(messages="hi")),
        ("message not object", chat_body(messages=["hi"])),
        ("no image", no_image),
        ("two images", two_images),
        ("assistant role", assistant),
        ("unknown part", bad_part),
        ("text not str", bad_text),
        ("content not str/list", bad_content),
        ("bad base64", _with_image_url("data:image/png;base64,@@@not base64@@@")),
        (
            "not an image",
            _with_image_url("data:image/png;base64," + base64.b64encode(b"hello").decode()),
        ),
        ("declared png is jpeg", _with_image_url(data_url(fmt="JPEG", mime="png"))),
        ("gif type", _with_image_url("data:image/gif;base64,R0lGODlh")),
        ("remote url", _with_image_url("https://example.com/cat.png")),
        ("url not str", _with_image_url(7)),
        ("huge image", _with_image_url("data:image/png;base64," + _png_b64(4097, 4097))),  # bomb
        ("n string", chat_body(n="3")),
        ("n zero", chat_body(n=0)),
        ("n too many", chat_body(n=100_000)),
        ("n bool", chat_body(n=True)),
        ("temperature string", chat_body(temperature="hot")),
        ("temperature range", chat_body(temperature=5)),
        ("logprobs string", chat_body(logprobs="yes")),
        ("top_logprobs range", chat_body(logprobs=True, top_logprobs=50)),
        ("top_logprobs without logprobs", chat_body(top_logprobs=3)),
        ("max_tokens negative", chat_body(max_tokens=-1)),
        ("max_tokens float", chat_body(max_tokens=1.5)),
        ("seed negative", chat_body(seed=-1)),
        ("seed float", chat_body(seed=1.5)),
        ("response_format string", chat_body(response_format="json")),
        ("response_format unknown", chat_body(response_format={"type": "xml"})),
        ("schema missing", chat_body(response_format={"type": "json_schema", "json_schema": {}})),
        ("stream", chat_body(stream=True)),
    ]


@pytest.mark.parametrize(("case", "body"), _bad_bodies(), ids=[c for c, _ in _bad_bodies()])
def test_malformed_requests_get_400(http: httpx.Client, case: str, body: Any) -> None:
    err = assert_openai_error(http.post("/chat/completions", json=body), 400)
    assert err["type"] == "invalid_request_error"


@pytest.mark.parametrize(
    "raw", [b"", b"{not json", b"\xff\xfe\x00garbage", b'{"model": "m", "messages": [}']
)
def test_unparseable_json_gets_400(http: httpx.Client, raw: bytes) -> None:
    resp = http.post("/chat/completions", content=raw, headers={"content-type": "application/json"})
    assert assert_openai_error(resp, 400)["code"] == "invalid_json"


def test_deeply_nested_json_gets_400(http: httpx.Client) -> None:
    raw = b"[" * 100_000 + b"]" * 100_000
    resp = http.post("/chat/completions", content=raw)
    assert assert_openai_error(resp, 400)["code"] == "invalid_json"


def _parser_body(system: str = "", messages: Any = None) -> dict[str, Any]:
    """A description-parser request (the parser's schema name) to the served model."""
    from vlmsearch.vlm.description_llm import PARSER_SCHEMA_NAME

    fmt = {"type": "json_schema", "json_schema": {"name": PARSER_SCHEMA_NAME, "schema": {}}}
    if messages is None:
        messages = [{"role": "system", "content": system}, {"role": "user", "content": "red"}]
    return {"model": "recording-vlm", "response_format": fmt, "messages": messages}


_VOCAB = "VOCABULARY: "


@pytest.mark.parametrize(
    "body",
    [
        _parser_body(_VOCAB + "[" * 100_000),  # RecursionError was a 500
        _parser_body(_VOCAB + '{"attributes": {"color": {"values": "red"}}}'),  # read as r, e, d
        _parser_body(_VOCAB + '{"attributes": {}}'),
        _parser_body(_VOCAB + '{"attributes": {"color": {"values": ["red", 1]}}}'),
        _parser_body(_VOCAB + '{"attributes": {"color": {"values": ["a", "b"], "synonyms": 3}}}'),
        _parser_body(messages=5),  # TypeError was a 500
        _parser_body(messages=True),
        _parser_body(messages=1.5),
        _parser_body(messages="hi"),
        _parser_body(messages={"role": "system"}),
        _parser_body(messages=[5]),
    ],
    ids=lambda b: str(b["messages"])[:60],
)
def test_malformed_parser_requests_get_400(http: httpx.Client, body: dict[str, Any]) -> None:
    err = assert_openai_error(http.post("/chat/completions", json=body), 400)
    assert err["type"] == "invalid_request_error"
    assert "VOCABULARY" in err["message"] or "messages" in err["message"]


def test_a_well_formed_parser_request_still_answers(http: httpx.Client) -> None:
    vocab = '{"attributes": {"color": {"values": ["red", "blue"]}}}'
    resp = http.post("/chat/completions", json=_parser_body(_VOCAB + vocab))
    assert resp.status_code == 200, resp.text
    answer = json.loads(resp.json()["choices"][0]["message"]["content"])
    assert answer["attributes"]["color"]["weights"] == {"red": 1.0, "blue": 0.0}


@pytest.mark.parametrize(
    "content_type", ["text/plain", "text/plain; charset=utf-8", "application/x-www-form-urlencoded"]
)
def test_json_under_another_content_type_gets_415(http: httpx.Client, content_type: str) -> None:
    raw = json.dumps(chat_body()).encode()
    resp = http.post("/chat/completions", content=raw, headers={"content-type": content_type})
    err = assert_openai_error(resp, 415)
    assert err["code"] == "unsupported_media_type"
    for ok in ("application/json", "application/json; charset=utf-8", "application/vnd.x+json"):
        resp = http.post("/chat/completions", content=raw, headers={"content-type": ok})
        assert resp.status_code == 200, (ok, resp.text)


def test_fault_validation() -> None:
    from vlmsearch.errors import ConfigError

    with pytest.raises(ConfigError):
        Fault(status=200)
    with pytest.raises(ConfigError):
        Fault(delay_s=-1.0)


def test_body_over_limit_gets_413(http: httpx.Client) -> None:
    big = chat_body()
    big["messages"][1]["content"][0]["text"] = "x" * (300 * 1024)
    err = assert_openai_error(http.post("/chat/completions", json=big), 413)
    assert err["code"] == "request_too_large"

    def chunks() -> Iterator[bytes]:  # chunked upload: no Content-Length to trust
        for _ in range(40):
            yield b"x" * 8192

    assert_openai_error(http.post("/chat/completions", content=chunks()), 413)
    assert http.post("/chat/completions", json=chat_body()).status_code == 200


def test_default_limit_is_8_mib_and_accepts_bodies_below() -> None:
    app = create_app(RecordingBackend())
    with ServerThread(app) as srv, httpx.Client(base_url=srv.base_url, timeout=20) as c:
        resp = c.post("/chat/completions", content=b"{" + b" " * (8 * 1024 * 1024 + 1))
        assert_openai_error(resp, 413)
        padded = chat_body(padding="y" * (7 * 1024 * 1024))
        assert c.post("/chat/completions", json=padded).status_code == 200


def test_unknown_route_and_method_are_openai_errors(http: httpx.Client) -> None:
    assert_openai_error(http.get("/chat/completions"), 405)
    assert_openai_error(http.post("/v2/anything", json={}), 404)


def test_backend_crash_is_500_and_server_keeps_serving(
    http: httpx.Client, recorder: RecordingBackend
) -> None:
    recorder.raise_next = ZeroDivisionError("boom")
    err = assert_openai_error(http.post("/chat/completions", json=chat_body()), 500)
    assert err["type"] == "server_error" and "ZeroDivisionError" in err["message"]
    assert http.post("/chat/completions", json=chat_body()).status_code == 200


def test_backend_user_error_is_400(http: httpx.Client, recorder: RecordingBackend) -> None:
    from vlmsearch.vlm.base import CapabilityError

    recorder.raise_next = CapabilityError("no logprobs here")
    err = assert_openai_error(http.post("/chat/completions", json=chat_body()), 400)
    assert err["code"] == "CapabilityError"


def test_survives_garbage_on_the_socket(server: ServerThread, http: httpx.Client) -> None:
    for junk in (b"\x00\x01\x02garbage\r\n\r\n", b"GET / HTTP/1.1\r\nHost: x\r\n" + b"A" * 70000):
        with socket.create_connection((server.host, server.port), timeout=5) as s:
            s.sendall(junk)
            s.settimeout(5)
            with contextlib.suppress(TimeoutError, ConnectionError):
                s.recv(1024)
    # a truncated body: the client promises more than it sends, then hangs up
    with socket.create_connection((server.host, server.port), timeout=5) as s:
        s.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Length: 5000\r\n\r\n{")
    assert http.post("/chat/completions", json=chat_body()).status_code == 200
    assert http.get("/models").status_code == 200


def test_concurrent_requests(http: httpx.Client) -> None:
    results: list[int] = []

    def hit() -> None:
        with httpx.Client(base_url=str(http.base_url), timeout=10) as c:
            results.append(c.post("/chat/completions", json=chat_body()).status_code)

    threads = [threading.Thread(target=hit) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert results == [200] * 8


# -- fault hook -----------------------------------------------------------------------------


def test_fault_hook_rewrites_answers() -> None:
    faults: list[Any] = [
        "not json",
        Fault(refusal="I can't help with that."),
        Fault(text='{"a": 1', finish_reason="length"),
        Fault(status=429, retry_after=0.5),
        None,
    ]
    seen: list[dict[str, Any]] = []

    def hook(body: dict[str, Any]) -> str | Fault | None:
        seen.append(body)
        return faults[len(seen) - 1]

    app = create_app(RecordingBackend(), fault=hook)
    with ServerThread(app) as srv, httpx.Client(base_url=srv.base_url) as c:
        outs = [c.post("/chat/completions", json=chat_body(n=2, logprobs=True)) for _ in faults]
    text = outs[0].json()["choices"]
    assert [ch["message"]["content"] for ch in text] == ["not json", "not json"]
    assert text[0]["logprobs"] is None  # replaced text keeps no stale logprobs
    refusal = outs[1].json()["choices"][0]
    assert refusal["message"] == {
        "role": "assistant",
        "content": None,
        "refusal": "I can't help with that.",
    }
    assert refusal["finish_reason"] == "stop"
    truncated = outs[2].json()["choices"][0]
    assert truncated["finish_reason"] == "length" and truncated["message"]["content"] == '{"a": 1'
    assert outs[3].status_code == 429 and outs[3].headers["retry-after"] == "0.5"
    assert outs[3].json()["error"]["type"] == "rate_limit_error"
    assert outs[4].json()["choices"][0]["message"]["content"] == '{"i": 0}'
    assert seen[0]["model"] == "recording-vlm"


def test_fault_hook_crash_is_500() -> None:
    def hook(body: dict[str, Any]) -> str | None:
        raise RuntimeError("hook bug")

    app = create_app(RecordingBackend(), fault=hook)
    with ServerThread(app) as srv, httpx.Client(base_url=srv.base_url) as c:
        assert_openai_error(c.post("/chat/completions", json=chat_body()), 500)
        assert c.get("/models").status_code == 200


def test_server_thread_stops() -> None:
    srv = ServerThread(create_app(RecordingBackend())).start()
    port = srv.port
    srv.stop()
    with pytest.raises(httpx.HTTPError):
        httpx.get(f"http://127.0.0.1:{port}/v1/models", timeout=1)


# -- CLI ------------------------------------------------------------------------------------


def test_is_loopback() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert is_loopback("127.1.2.3") and is_loopback("[::1]")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")
    assert not is_loopback("example.com") and not is_loopback("::")


@pytest.mark.parametrize(
    "argv",
    [
        ["serve", "--host", "0.0.0.0"],
        ["serve", "--host", "::"],
        ["serve", "--port", "0"],
        ["serve", "--port", "70000"],
        ["serve", "--port", "http"],
        ["serve", "--max-body-mb", "0"],
    ],
)
def test_cli_serve_refuses(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("vlmsearch: error:") and err.count("\n") == 1


def test_cli_serve_port_in_use(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["serve", "--port", str(port)]) == 2
    assert "cannot bind" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_cli_serve_end_to_end() -> None:
    """`vlmsearch serve` in a subprocess answers /v1/models and stops on terminate."""
    pytest.importorskip("vlmsearch.vlm.embedded")
    port = _free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vlmsearch.cli",
            "serve",
            "--port",
            str(port),
            "--log-level",
            "error",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                resp = httpx.get(f"http://127.0.0.1:{port}/v1/models", timeout=1)
                break
            except httpx.HTTPError:
                assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
                assert time.monotonic() < deadline, "server did not start within 20 s"
                time.sleep(0.1)
        assert resp.status_code == 200
        assert json.loads(resp.text)["data"][0]["object"] == "model"
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
