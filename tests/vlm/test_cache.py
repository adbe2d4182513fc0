"""Response cache: keys, hit/miss, replay, concurrent processes, corruption recovery."""

from __future__ import annotations

import multiprocessing as mp
import sqlite3
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vlmsearch.errors import VlmsearchError
from vlmsearch.vlm import (
    AttributeQuery,
    CachedBackend,
    CacheMissError,
    Capabilities,
    Choice,
    EmbeddedVLM,
    ResponseCache,
    TokenLogprob,
    Usage,
    VLMRequest,
    VLMResponse,
    get_interface,
    query_vlm,
    request_key,
)
from vlmsearch.vlm.cache import check_cache_file
from vlmsearch.world import degrade, render

sys.path.insert(0, str(Path(__file__).parent))
import cache_worker

ATTRS = [
    AttributeQuery("color", ("red", "blue", "green")),
    AttributeQuery("shape", ("circle", "star")),
]


class CountingBackend:
    """Wraps the embedded VLM, counts calls, and holds a secret that must never be cached."""

    name = "counting"
    model = "embedded-pixel-v1"
    capabilities = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)

    def __init__(self) -> None:
        self.calls = 0
        self.api_key = "sk-SECRET-never-store-me"
        self._inner = EmbeddedVLM()

    def complete(self, request: VLMRequest) -> VLMResponse:
        self.calls += 1
        return self._inner.complete(request)


@pytest.fixture
def image() -> np.ndarray:
    rng = np.random.default_rng(0)
    return degrade(render({"color": "blue", "shape": "star", "pattern": "dotted"}, rng), 0.3, rng)


def test_round_trip_keeps_every_field(tmp_path: Path) -> None:
    resp = VLMResponse(
        (
            Choice("B", (TokenLogprob("B", -0.1, (("B", -0.1), ("A", -2.5))),), "stop"),
            Choice('{"x": 1}', None, "length"),
        ),
        model="m",
        usage=Usage(120, 7),
        latency_s=0.25,
    )
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        assert cache.get_by_key("k") is None
        cache.put_by_key("k", resp)
        got = cache.get_by_key("k")
    assert got is not None and got.cached
    assert replace(got, cached=False) == resp
    assert (cache.hits, cache.misses) == (1, 1)


def test_key_covers_what_determines_an_answer(image: np.ndarray) -> None:
    (req,) = get_interface("sampling").build_requests(image, ATTRS, seed=1)
    k = request_key("b", "m", req)
    assert k == request_key("b", "m", replace(req))
    variants = [
        request_key("b2", "m", req),
        request_key("b", "m2", req),
        request_key("b", "m", replace(req, interface="x")),
        request_key("b", "m", replace(req, prompt=req.prompt + " ")),
        request_key("b", "m", replace(req, system_prompt="")),
        request_key("b", "m", replace(req, json_schema=None)),
        request_key("b", "m", replace(req, image=image[::-1].copy())),
        request_key("b", "m", replace(req, sampling=replace(req.sampling, seed=2))),
        request_key("b", "m", replace(req, sampling=replace(req.sampling, temperature=0.5))),
        request_key("b", "m", replace(req, sampling=replace(req.sampling, n=3))),
    ]
    assert len({k, *variants}) == len(variants) + 1


def test_cached_backend_hits_and_misses(tmp_path: Path, image: np.ndarray) -> None:
    inner = CountingBackend()
    backend = CachedBackend(inner, ResponseCache(tmp_path / "c.sqlite"))
    assert (backend.name, backend.model, backend.capabilities) == (
        inner.name,
        inner.model,
        inner.capabilities,
    )
    first = query_vlm(backend, "direct-score", image, ATTRS, seed=0)
    second = query_vlm(backend, "direct-score", image, ATTRS, seed=0)
    assert inner.calls == 1 and not first.cached and second.cached
    assert second.latency_s == pytest.approx(first.latency_s)  # recorded latency kept
    for name in ATTRS:
        np.testing.assert_array_equal(
            first.distributions[name.name], second.distributions[name.name]
        )
    assert (backend.cache.hits, backend.cache.misses) == (1, 1)
    query_vlm(backend, "direct-score", image, ATTRS, seed=1)  # another seed: a new key
    assert inner.calls == 2
    assert b"SECRET" not in (tmp_path / "c.sqlite").read_bytes()


def test_replay_never_calls_the_backend(tmp_path: Path, image: np.ndarray) -> None:
    path = tmp_path / "c.sqlite"
    inner = CountingBackend()
    recorded = query_vlm(CachedBackend(inner, path), "token-logprob", image, ATTRS, seed=4)
    inner.calls = 0
    replaying = CachedBackend(inner, path, replay=True)
    again = query_vlm(replaying, "token-logprob", image, ATTRS, seed=4)
    assert inner.calls == 0 and again.cached and again.raw == recorded.raw
    with pytest.raises(CacheMissError):
        query_vlm(replaying, "token-logprob", image, ATTRS, seed=5)
    assert inner.calls == 0
    # no backend at all: name, model and capabilities come from the cache
    alone = CachedBackend(None, path, replay=True)
    assert (alone.name, alone.model) == ("counting", "embedded-pixel-v1")
    assert alone.capabilities == inner.capabilities
    assert query_vlm(alone, "token-logprob", image, ATTRS, seed=4).raw == recorded.raw
    with pytest.raises(VlmsearchError):
        CachedBackend(None, path)  # recording needs a backend


def test_concurrent_processes_share_one_file(tmp_path: Path) -> None:
    path = str(tmp_path / "shared.sqlite")
    ctx = mp.get_context("spawn")
    with ctx.Pool(4) as pool:
        found = pool.map(cache_worker.write_and_read, [(path, w, 40) for w in range(4)])
    assert found == [40, 40, 40, 40]
    with ResponseCache(path) as cache:
        assert len(cache) == 4 * 32 + 8  # 32 private keys per worker, 8 shared ones
        assert cache.get_by_key("shared-0") is not None


def test_a_file_that_is_not_ours_is_refused_and_left_alone(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_bytes(b"this is not a database\x00" * 200)
    foreign = tmp_path / "app.sqlite"
    with sqlite3.connect(foreign) as conn:
        conn.execute("CREATE TABLE people (name TEXT)")
    before = {p: p.read_bytes() for p in (text, foreign)}
    for path in (text, foreign):
        with pytest.raises(VlmsearchError, match="not a vlmsearch response cache") as info:
            ResponseCache(path)
        assert "\n" not in str(info.value)
        with pytest.raises(VlmsearchError, match="not a vlmsearch response cache"):
            check_cache_file(path)
    assert {p: p.read_bytes() for p in before} == before  # untouched, nothing renamed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["app.sqlite", "notes.txt"]
    with sqlite3.connect(foreign) as conn:  # and no tables of ours were added
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
    assert tables == {"people"}


def test_damaged_cache_of_ours_is_moved_aside_and_recovered(
    tmp_path: Path, image: np.ndarray
) -> None:
    path = tmp_path / "c.sqlite"
    for round_ in range(2):
        cache = ResponseCache(path)
        cache.put_by_key("a", VLMResponse((Choice("x"),), "m"))
        cache.close()
        for suffix in ("-wal", "-shm"):
            (tmp_path / f"c.sqlite{suffix}").unlink(missing_ok=True)
        data = bytearray(path.read_bytes())
        data[100:] = (b"\x13garbage" * len(data))[: len(data) - 100]  # SQLite header, bad pages
        path.write_bytes(bytes(data))
        with pytest.warns(RuntimeWarning, match="unreadable"):
            cache = ResponseCache(path)
            assert cache.get_by_key("a") is None  # lost, but no crash
        backend = CachedBackend(CountingBackend(), cache)
        assert query_vlm(backend, "direct-probability", image, ATTRS, seed=0).ok
        assert len(cache) == 1
        cache.close()
        aside = "c.sqlite.corrupt" if round_ == 0 else "c.sqlite.corrupt.1"
        assert (tmp_path / aside).exists()  # a second recovery keeps the first copy
    with sqlite3.connect(path) as conn:  # the new file is a real SQLite database
        assert conn.execute("SELECT count(*) FROM responses").fetchone()[0] == 1


def test_unwritable_place_is_one_config_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a regular file where a folder should be: nothing can go there
    for path in (blocker / "c.sqlite", blocker / "sub" / "c.sqlite"):
        with pytest.raises(VlmsearchError, match="cannot open response cache") as info:
            ResponseCache(path)
        assert "\n" not in str(info.value)
    assert blocker.read_text() == "x"


def test_missing_folders_are_created(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "cache.sqlite"
    with ResponseCache(path) as cache:
        cache.put_by_key("k", VLMResponse((Choice("x"),), "m"))
    assert path.exists()
    with pytest.raises(VlmsearchError):
        ResponseCache(tmp_path)  # a folder is not a cache file


def test_request_level_get_and_put(tmp_path: Path, image: np.ndarray) -> None:
    backend = CountingBackend()
    (req,) = get_interface("verbal-topk").build_requests(image, ATTRS, seed=0)
    resp = backend.complete(req)
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        assert cache.get(backend, req) is None
        cache.put(backend, req, resp)
        got = cache.get(backend, req)
        assert got is not None and got.choices == resp.choices
        assert request_key(backend.name, backend.model, req) in cache
        assert cache.recorded_backends() == {
            ("counting", "embedded-pixel-v1"): backend.capabilities
        }
