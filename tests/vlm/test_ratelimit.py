"""Client rate limiter, provider simulator, declared capabilities and permuted letters.

The limiter and simulator run on a fake clock here (their behaviour, not seconds); the
HTTP behaviour is in tests/study/test_concurrency.py and test_client_http.py.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.vlm import EmbeddedVLM, query_vlm
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    CapabilityError,
    Choice,
    TokenLogprob,
    VLMRequest,
    VLMResponse,
    parse_capabilities,
)
from vlmsearch.vlm.client.openai_backend import OPENAI_CAPABILITIES
from vlmsearch.vlm.client.ratelimit import RateLimiter, per_worker_share, shared_limiter
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.interfaces.token_logprob import option_order
from vlmsearch.vlm.serve.provider_sim import ProviderSim
from vlmsearch.world import PAPER_VOCABULARY, degrade, render


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s


def test_request_bucket_paces_at_the_rate_after_one_burst() -> None:
    clock = FakeClock()
    lim = RateLimiter(rpm=600, clock=clock, sleep=clock.sleep)  # 10/s, burst 10
    starts = []
    for _ in range(60):
        lim.acquire()
        starts.append(clock.t)
    assert starts[:10] == [100.0] * 10  # the burst
    gaps = np.diff(starts[10:])
    np.testing.assert_allclose(gaps, 0.1, atol=1e-9)  # then exactly the rate
    # never more than rpm * t / 60 + burst in any window starting at 0
    assert starts[-1] - 100.0 == pytest.approx((60 - 10) / 10.0)
    st = lim.stats()
    assert st.acquired == 60 and st.waits == 50 and st.wait_s == pytest.approx(5.0)


def test_token_debt_blocks_until_paid() -> None:
    clock = FakeClock()
    lim = RateLimiter(tpm=6000, clock=clock, sleep=clock.sleep)  # 100 tokens/s, cap 100
    assert lim.acquire() == 0.0
    lim.charge(400)  # 100 in the bucket - 400 = -300: 3 s of debt
    waited = lim.acquire()
    assert waited == pytest.approx(3.0)
    assert lim.stats().tokens == 400


def test_hold_delays_everyone() -> None:
    clock = FakeClock()
    lim = RateLimiter(rpm=6000, clock=clock, sleep=clock.sleep)
    lim.hold(2.5)
    assert lim.acquire() == pytest.approx(2.5)
    lim.hold(math.nan)  # ignored
    lim.hold(-1)
    assert lim.acquire() == 0.0


def test_limiter_is_shared_and_thread_safe() -> None:
    a = shared_limiter(1e6, None)
    assert a is shared_limiter(1e6, None) and shared_limiter(None, None) is None
    lim = RateLimiter(rpm=1e9)
    threads = [
        threading.Thread(target=lambda: [lim.acquire() for _ in range(200)]) for _ in range(8)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert lim.stats().acquired == 1600
    assert per_worker_share(600, 4) == 150 and per_worker_share(None, 4) is None


@pytest.mark.parametrize("bad", [0, -1, math.nan, math.inf, "10", True])
def test_bad_rates(bad: object) -> None:
    with pytest.raises(ConfigError, match="--rpm"):
        RateLimiter(rpm=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="--tpm"):
        RateLimiter(tpm=bad)  # type: ignore[arg-type]


def test_provider_sim_limits_and_says_when() -> None:
    clock = FakeClock()
    sim = ProviderSim(rpm=60, clock=clock, burst_s=2.0)  # 1/s, burst 2
    assert sim.admit() is None and sim.admit() is None
    wait = sim.admit()
    assert wait == pytest.approx(1.0)
    assert sim.retry_headers(0.25) == {"Retry-After": "1", "retry-after-ms": "250"}
    clock.t += wait
    assert sim.admit() is None
    assert sim.stats().admitted == 3 and sim.stats().rate_limited == 1
    jit = ProviderSim(0.5, 0.1, seed=1)
    d = [jit.delay() for _ in range(200)]
    assert min(d) >= 0.4 and max(d) <= 0.6 and len(set(d)) > 100
    assert ProviderSim(0.5, 0.1, seed=1).delay() == d[0]  # seeded
    for kwargs in ({"latency_s": -1.0}, {"jitter_s": math.nan}, {"rpm": 0.0}):
        with pytest.raises(ConfigError):
            ProviderSim(**kwargs)  # type: ignore[arg-type]


def test_parse_capabilities() -> None:
    caps = parse_capabilities("no-n, no-logprobs", OPENAI_CAPABILITIES)
    assert not caps.n and not caps.logprobs and caps.max_top_logprobs == 0 and caps.json_schema
    assert not parse_capabilities("no-json-schema", OPENAI_CAPABILITIES).json_schema
    assert parse_capabilities(None, OPENAI_CAPABILITIES) == OPENAI_CAPABILITIES
    with pytest.raises(CapabilityError, match=r"unknown capability 'no-vision'.*known: no-n"):
        parse_capabilities("no-n,no-vision", OPENAI_CAPABILITIES)


# -- Token-Logprob: permuted option letters ---------------------------------------------------

COLOR = AttributeQuery("color", ("red", "green", "blue", "yellow", "purple"))
REMOTE = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)


class LetterBiased:
    """A remote 'model' that always puts most mass on letter A, whatever the options."""

    name = "biased"
    model = "biased"
    capabilities = REMOTE

    def __init__(self) -> None:
        self.prompts: list[str] = []

    def complete(self, request: VLMRequest) -> VLMResponse:
        self.prompts.append(request.prompt)
        top = (("A", math.log(0.6)), ("B", math.log(0.25)), ("C", math.log(0.15)))
        return VLMResponse((Choice("A", (TokenLogprob("A", math.log(0.6), top),), "length"),), "m")


def test_permutation_is_seeded_and_spreads_a_letter_bias() -> None:
    assert option_order(COLOR, 3) == option_order(COLOR, 3)
    orders = {option_order(COLOR, s) for s in range(40)}
    assert len(orders) > 20 and all(sorted(o) == list(range(5)) for o in orders)
    be = LetterBiased()
    image = np.zeros((8, 8, 3), np.uint8)
    favoured = []
    for seed in range(40):
        res = query_vlm(be, "token-logprob", image, [COLOR], seed=seed)
        assert res.distributions is not None
        q = res.distributions["color"]
        # the letter A's 0.6 went to the value listed first in this request, not to "red"
        first = COLOR.values[option_order(COLOR, seed)[0]]
        assert int(np.argmax(q)) == COLOR.values.index(first)
        favoured.append(first)
        assert f"A. {first}" in be.prompts[-1]
    assert len(set(favoured)) == 5  # the bias is spread over every value
    fixed = query_vlm(be, "token-logprob:permute=false", image, [COLOR], seed=0)
    assert fixed.distributions is not None and int(np.argmax(fixed.distributions["color"])) == 0


def test_permutation_is_undone_before_fusion() -> None:
    """An order-blind model gives the same q over V_a whatever letters the values got."""
    rng = np.random.default_rng(4)
    attrs = [AttributeQuery(f.name, f.values) for f in PAPER_VOCABULARY]
    obj = {f.name: f.values[1] for f in PAPER_VOCABULARY}
    image = degrade(render(obj, rng), 0.3, rng)
    vlm = EmbeddedVLM(profile="ideal")
    plain = query_vlm(vlm, "token-logprob:permute=false", image, attrs, seed=11)
    mixed = query_vlm(vlm, "token-logprob:permute=true", image, attrs, seed=11)
    assert plain.distributions is not None and mixed.distributions is not None
    for a in attrs:
        q0, q1 = plain.distributions[a.name], mixed.distributions[a.name]
        assert int(np.argmax(q1)) == a.values.index(obj[a.name]) == int(np.argmax(q0))
        np.testing.assert_allclose(q1, q0, atol=0.05)
    itf = get_interface("token-logprob")
    assert not itf.permutes(vlm.capabilities) and itf.permutes(REMOTE) and not itf.permutes(None)
