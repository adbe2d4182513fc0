"""What makes `vlmsearch vlm serve` behave like a hosted provider: latency and a rate limit.

`ProviderSim(latency_s, jitter_s, rpm, seed)` is consulted by the server for every chat
request before the fault hook and the backend: past `rpm` requests per minute it answers
429 ``rate_limit_exceeded`` with ``Retry-After`` (whole seconds, rounded up) and
``retry-after-ms`` (what the openai client and our backend read first) saying when the
next request would be admitted; otherwise the answer is delayed by ``latency_s`` plus a
uniform draw in [-jitter_s, +jitter_s] (never below 0), from a generator seeded with
`seed`. The limit is a token bucket refilled at rpm / 60 per second holding `burst_s`
seconds of the rate (default 2, at least one request): twice the client's
(`vlm.client.ratelimit.RateLimiter`), so a client that paces itself at the rate is not refused
for the jitter of arrival times, while no client gets more than rpm in the long run.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vlmsearch.errors import ConfigError

__all__ = ["ProviderSim", "ProviderStats"]


@dataclass(frozen=True)
class ProviderStats:
    """Requests admitted and answered 429 so far."""

    admitted: int = 0
    rate_limited: int = 0


def _check(value: float, flag: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{flag} must be a finite number, got {value!r}")
    if value < 0 or (positive and value == 0):
        raise ConfigError(f"{flag} must be {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


class ProviderSim:
    """Latency (with jitter) and a requests-per-minute limit, thread-safe."""

    def __init__(
        self,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        rpm: float | None = None,
        *,
        seed: int = 0,
        burst_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.latency_s = _check(latency_s, "--latency-ms")
        self.jitter_s = _check(jitter_s, "--jitter-ms")
        self.rpm = None if rpm is None else _check(rpm, "--rpm", positive=True)
        self._clock = clock
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        burst = _check(burst_s, "burst_s", positive=True)
        self._cap = 0.0 if self.rpm is None else max(1.0, self.rpm / 60.0 * burst)
        self._level = self._cap
        self._t = clock()
        self._admitted = self._limited = 0

    def admit(self) -> float | None:
        """None if a request may go ahead now (it is counted), else the seconds until one may."""
        with self._lock:
            if self.rpm is not None:
                now = self._clock()
                self._level = min(self._cap, self._level + (now - self._t) * self.rpm / 60.0)
                self._t = now
                if self._level < 1.0:
                    self._limited += 1
                    return (1.0 - self._level) * 60.0 / self.rpm
                self._level -= 1.0
            self._admitted += 1
            return None

    def delay(self) -> float:
        """Seconds to hold an admitted request's answer: latency ± jitter, at least 0."""
        if self.jitter_s == 0:
            return self.latency_s
        with self._lock:
            j = float(self._rng.uniform(-self.jitter_s, self.jitter_s))
        return max(0.0, self.latency_s + j)

    @staticmethod
    def retry_headers(wait_s: float) -> dict[str, str]:
        """The 429's Retry-After (whole seconds, rounded up) and retry-after-ms headers."""
        return {
            "Retry-After": str(max(1, math.ceil(wait_s))),
            "retry-after-ms": str(max(1, math.ceil(wait_s * 1000.0))),
        }

    def stats(self) -> ProviderStats:
        with self._lock:
            return ProviderStats(self._admitted, self._limited)

    def __repr__(self) -> str:
        return (
            f"ProviderSim(latency_s={self.latency_s:g}, jitter_s={self.jitter_s:g}, rpm={self.rpm})"
        )
