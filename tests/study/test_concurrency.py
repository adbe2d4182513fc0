"""Concurrent episodes against a real server over HTTP with the real openai client.

`trials.csv` must be byte-identical to a serial run (and to the in-process embedded VLM)
whatever the concurrency and the order answers come back in; retries after 429s must be
counted in timing.csv; a rate limit must hold. Servers: uvicorn on 127.0.0.1 only.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.concurrency import MAX_CONCURRENCY, ClientLimits
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.executors import ThreadExecutor, make_executor
from vlmsearch.study.search_study import run_search_study
from vlmsearch.vlm import make_backend
from vlmsearch.vlm.serve.provider_sim import ProviderSim
from vlmsearch.vlm.serve.server import Fault, ServerThread, create_app

QUICK = get_preset("quick")
CONDS = parse_conditions("random,eig:0.5:0.5")
#: The server answers as the study's in-process VLM would (the preset's `vlm` section).
SERVED = make_backend("embedded", vlm=QUICK.vlm)
MODEL = SERVED.model
TRIALS = 3


def _study(out: Path, backend: BackendSpec | None = None, **kw: Any) -> pd.DataFrame:
    kw.setdefault("executor", "serial")
    run_search_study(
        QUICK, CONDS, out, trials=TRIALS, backend=backend, progress=False, plot=False, **kw
    )
    return pd.read_csv(out / "timing.csv")


@pytest.fixture(scope="module")
def jittery() -> Iterator[ServerThread]:
    """Answers held 0-20 ms at random, so concurrent answers come back out of order."""
    app = create_app(SERVED, provider=ProviderSim(0.01, 0.01, seed=5))
    with ServerThread(app) as srv:
        yield srv


@pytest.fixture(scope="module")
def serial_http(jittery: ServerThread, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    _study(out, BackendSpec(kind="openai", model=MODEL, base_url=jittery.base_url))
    return out


def test_concurrent_trials_are_byte_identical_to_serial(
    jittery: ServerThread, serial_http: Path, tmp_path: Path
) -> None:
    spec = BackendSpec(kind="openai", model=MODEL, base_url=jittery.base_url)
    timing = _study(tmp_path / "c6", spec, executor="local", concurrency=6)
    serial = (serial_http / "trials.csv").read_bytes()
    assert (tmp_path / "c6" / "trials.csv").read_bytes() == serial
    # 2 processes x 3 threads each
    _study(tmp_path / "w2c3", spec, executor="local", workers=2, concurrency=3)
    assert (tmp_path / "w2c3" / "trials.csv").read_bytes() == serial
    # ... and to the embedded VLM in this process: HTTP changes nothing but the clock
    _study(tmp_path / "local")
    assert (tmp_path / "local" / "trials.csv").read_bytes() == serial
    assert len(timing) == TRIALS * len(CONDS)
    assert (timing["vlm_requests"] > 0).all() and (timing["vlm_retries"] == 0).all()
    cfg = json.loads((tmp_path / "c6" / "config.json").read_text())
    assert "concurrency" not in json.dumps(cfg["backend"])  # not part of the identity


class FirstTimeRateLimited:
    """Answer 429 (Retry-After 20 ms) the first time every third distinct request arrives."""

    def __init__(self) -> None:
        self.seen: set[str] = set()
        self.refused = 0
        self._lock = threading.Lock()

    def __call__(self, body: dict[str, Any]) -> Fault | None:
        key = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
        with self._lock:
            if key in self.seen or int(key[:4], 16) % 3:
                self.seen.add(key)
                return None
            self.seen.add(key)
            self.refused += 1
        return Fault(status=429, headers=(("retry-after-ms", "20"),))


def test_retries_after_429_are_counted_in_timing(serial_http: Path, tmp_path: Path) -> None:
    hook = FirstTimeRateLimited()
    with ServerThread(create_app(SERVED, fault=hook)) as srv:
        spec = BackendSpec(kind="openai", model=MODEL, base_url=srv.base_url)
        timing = _study(tmp_path / "r", spec, executor="local", concurrency=4)
    assert hook.refused > 0
    assert int(timing["vlm_retries"].sum()) == hook.refused  # every retry, in its trial
    assert (timing.loc[timing["vlm_retries"] > 0, "vlm_wait_s"] >= 0.02 - 1e-6).all()
    assert (tmp_path / "r" / "trials.csv").read_bytes() == (serial_http / "trials.csv").read_bytes()


def test_rate_limit_holds_against_a_limiting_server(serial_http: Path, tmp_path: Path) -> None:
    """Client --rpm at the server's --rpm: the server's limit is never hit hard, the
    requests arrive no faster than the rate, and the trials are the serial ones."""
    sim = ProviderSim(rpm=1200.0)  # 20 requests/s
    with ServerThread(create_app(SERVED, provider=sim)) as srv:
        spec = BackendSpec(kind="openai", model=MODEL, base_url=srv.base_url)
        t0 = time.monotonic()
        timing = _study(tmp_path / "rl", spec, executor="local", concurrency=6, rpm=1200.0)
        wall = time.monotonic() - t0
    st = sim.stats()
    sent = int(timing["vlm_requests"].sum() + timing["vlm_retries"].sum())
    assert st.admitted == int(timing["vlm_requests"].sum())
    assert st.rate_limited == int(timing["vlm_retries"].sum()) <= sent // 20
    # a burst of one second (20), then at most 20 a second
    assert st.admitted <= 20 + 20 * wall
    assert (tmp_path / "rl" / "trials.csv").read_bytes() == (
        serial_http / "trials.csv"
    ).read_bytes()


def test_thread_executor_bounds_the_tasks_in_flight() -> None:
    running, peak = [0], [0]
    lock = threading.Lock()

    def task(i: int) -> int:
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.002)
        with lock:
            running[0] -= 1
        return i * i

    out = dict(ThreadExecutor(5).run(task, list(range(40))))
    assert out == {i: i * i for i in range(40)} and peak[0] <= 5


def _square_or_fail(i: int) -> int:
    if i == 7:
        raise ConfigError("task 7 is bad")
    return i * i


def test_processes_of_threads_run_every_task_once_and_pass_errors_on() -> None:
    ex = make_executor("local", workers=2, concurrency=3)
    out = dict(ex.run(_square_or_fail, [i if i != 7 else 0 for i in range(20)]))
    assert out == {i: (i if i != 7 else 0) ** 2 for i in range(20)}
    with pytest.raises(ConfigError, match="task 7 is bad"):
        list(ex.run(_square_or_fail, list(range(20))))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "local", "concurrency": 0}, "--concurrency must be an integer in"),
        ({"name": "local", "concurrency": MAX_CONCURRENCY + 1}, "--concurrency must be"),
        ({"name": "serial", "concurrency": 4}, "threads of one process"),
    ],
)
def test_bad_concurrency(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_executor(**kwargs)


def test_rates_are_checked_and_shared_over_processes(tmp_path: Path) -> None:
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="--rpm"):
            ClientLimits(rpm=bad)
        with pytest.raises(ConfigError, match="--tpm"):
            ClientLimits(tpm=bad)
    with pytest.raises(ConfigError, match="remote backends"):
        _study(tmp_path / "x", rpm=60.0)  # the embedded VLM runs in-process
    assert not (tmp_path / "x").exists()


def test_serve_rate_limit_answers_429_with_retry_after_and_is_waited_out_exactly() -> None:
    """Against `ProviderSim(rpm=120)` with no client limit: the burst past the bucket is
    refused 429 with retry-after-ms; the client waits exactly that, retries and succeeds;
    every refusal is one retry in the meter."""
    import numpy as np

    from vlmsearch.vlm import query_vlm
    from vlmsearch.vlm.base import AttributeQuery
    from vlmsearch.vlm.client.openai_backend import OpenAIBackend

    sim = ProviderSim(rpm=120.0, burst_s=1.0)  # 2 a second, a burst of 2
    attrs = [AttributeQuery("color", ("red", "green", "blue"))]
    image = np.zeros((16, 16, 3), np.uint8)
    with ServerThread(create_app(SERVED, provider=sim)) as srv:
        be = OpenAIBackend(MODEL, base_url=srv.base_url, max_retries=30)
        waits: list[float] = []
        be._sleep = waits.append  # type: ignore[method-assign]  # record, do not sleep ...
        # ... so the retries arrive at once and are refused again: each says how long
        results = [query_vlm(be, "direct-score", image, attrs, seed=i) for i in range(2)]
        assert all(r.ok and r.retries == 0 for r in results)  # the burst
        with pytest.raises(Exception, match="failed after 31 attempt"):
            query_vlm(be, "direct-score", image, attrs, seed=9)
        assert len(waits) == 30 and all(0 < w <= 0.5 + 1e-3 for w in waits)
        del be._sleep  # now wait for real: the Retry-After is exact, so one retry suffices
        time.sleep(0.6)
        sim_before = sim.stats().rate_limited
        r = query_vlm(be, "direct-score", image, attrs, seed=10)
        assert r.ok
    snap = be.meter.snapshot()
    assert snap.attempts - snap.requests == sim.stats().rate_limited and snap.failures == 1
    assert sim.stats().rate_limited - sim_before == r.retries <= 1


class SlowDirect:
    """A remote-looking backend answering Direct-Score after 50 ms, recording overlap."""

    name = "slow"
    model = "slow"

    def __init__(self) -> None:
        from vlmsearch.vlm.base import Capabilities

        self.capabilities = Capabilities(json_schema=True)
        self.in_flight = self.peak = 0
        self._lock = threading.Lock()

    def complete(self, request: Any) -> Any:
        from vlmsearch.vlm.base import Choice, VLMResponse

        with self._lock:
            self.in_flight += 1
            self.peak = max(self.peak, self.in_flight)
        time.sleep(0.05)
        with self._lock:
            self.in_flight -= 1
        (a,) = request.attributes
        first = int(request.image[0, 0, 0]) % len(a.values)
        scores = {v: (10 if i == first else 1) for i, v in enumerate(a.values)}
        return VLMResponse((Choice(json.dumps({a.name: scores})),), "slow")


def test_a_steps_queries_go_out_together_and_come_back_in_order() -> None:
    import numpy as np

    from vlmsearch.study.concurrency import query_pool
    from vlmsearch.vlm.base import AttributeQuery
    from vlmsearch.vlm.perception_pipeline import Perception

    be = SlowDirect()
    attrs = (AttributeQuery("color", ("red", "green", "blue")),)
    images = [np.full((8, 8, 3), i, np.uint8) for i in range(6)]
    together = Perception(be, "direct-score", attrs, pool=query_pool(6))
    replies = together.query_many([(im, i) for i, im in enumerate(images)])
    assert be.peak == 6  # all six in flight at once
    assert [int(np.argmax(d["color"])) for d, _, _ in replies] == [i % 3 for i in range(6)]
    assert together.requests == 6
    be.peak = 0
    alone = Perception(be, "direct-score", attrs)
    assert [r[0] is not None for r in alone.query_many([(im, 0) for im in images])] == [True] * 6
    assert be.peak == 1
