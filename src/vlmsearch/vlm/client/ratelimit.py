"""A token-bucket rate limiter for requests and tokens per minute, shared by threads.

`RateLimiter(rpm, tpm)` is what one process sends to a provider: every HTTP attempt of the
OpenAI backend first takes a request from the request bucket (`acquire`), and the tokens a
finished request used are charged to the token bucket afterwards (`charge`; the size of an
answer is only known once it is there). Both buckets refill continuously at rpm / 60 and
tpm / 60 per second and hold at most `burst_s` seconds of their rate (at least one
request), so a process never sends more than ``rpm * (t / 60) + burst`` requests in any
t seconds. `acquire` waits while the token bucket is in debt (below zero), so a study
that used more tokens than tpm allows pauses until the debt is paid.

One limiter per (rpm, tpm, burst_s) per process (`shared_limiter`): every backend and
every concurrent episode of a process draw from the same buckets. Separate processes
(a local process pool, Ray workers) each hold their own, so give each one its share of
the provider's limit (`per_worker_share`).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from vlmsearch.errors import ConfigError

__all__ = [
    "DEFAULT_BURST_S",
    "LimiterStats",
    "RateLimiter",
    "check_rate",
    "per_worker_share",
    "shared_limiter",
]

_EPS = 1e-9  # rounding slack of a bucket level (a refill lands a hair below 1.0)
_EPS_S = 1e-6  # waits shorter than a microsecond are not waited

#: Seconds of the allowed rate a bucket may hold (the largest burst after a quiet spell).
DEFAULT_BURST_S = 1.0


def check_rate(value: float | None, flag: str) -> float | None:
    """`value` as a float, or `ConfigError` unless it is None or a finite number > 0."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{flag} must be a number > 0, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{flag} must be a finite number > 0, got {value!r}")
    return float(value)


def per_worker_share(value: float | None, workers: int) -> float | None:
    """Each of `workers` processes' share of a per-minute limit (None stays None)."""
    if value is None:
        return None
    return float(value) / max(1, int(workers))


@dataclass(frozen=True)
class LimiterStats:
    """How often and how long `acquire` waited, and what was charged."""

    acquired: int = 0
    waits: int = 0
    wait_s: float = 0.0
    tokens: int = 0


class RateLimiter:
    """Requests-per-minute and tokens-per-minute buckets (either may be None: unlimited).

    `clock` and `sleep` are injectable for tests (default: `time.monotonic`, `time.sleep`).
    Thread-safe; `acquire` sleeps outside the lock.
    """

    def __init__(
        self,
        rpm: float | None = None,
        tpm: float | None = None,
        *,
        burst_s: float = DEFAULT_BURST_S,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.rpm = check_rate(rpm, "--rpm")
        self.tpm = check_rate(tpm, "--tpm")
        if not (math.isfinite(burst_s) and burst_s > 0):
            raise ConfigError(f"burst_s must be a finite number > 0, got {burst_s!r}")
        self.burst_s = float(burst_s)
        self._clock = clock
        self._sleep = sleep
        self._lock = threading.Lock()
        self._req_cap = 0.0 if self.rpm is None else max(1.0, self.rpm / 60.0 * self.burst_s)
        self._tok_cap = 0.0 if self.tpm is None else max(1.0, self.tpm / 60.0 * self.burst_s)
        self._req = self._req_cap  # start full: a fresh process may send one burst
        self._tok = self._tok_cap
        self._t = clock()
        self._hold_until = -math.inf
        self._acquired = self._waits = self._tokens = 0
        self._wait_s = 0.0

    @property
    def limited(self) -> bool:
        """Whether either bucket is set (an unlimited limiter only honours `hold`)."""
        return self.rpm is not None or self.tpm is not None

    def _refill(self, now: float) -> None:
        dt = max(0.0, now - self._t)
        self._t = now
        if self.rpm is not None:
            self._req = min(self._req_cap, self._req + dt * self.rpm / 60.0)
        if self.tpm is not None:
            self._tok = min(self._tok_cap, self._tok + dt * self.tpm / 60.0)

    def acquire(self) -> float:
        """Take one request (waiting for it, for a token debt to clear and for a `hold`);
        the seconds waited."""
        waited = 0.0
        while True:
            with self._lock:
                self._refill(self._clock())
                now = self._t
                need = max(0.0, self._hold_until - now)
                if self.rpm is not None and self._req < 1.0 - _EPS:
                    need = max(need, (1.0 - self._req) * 60.0 / self.rpm)
                if self.tpm is not None and self._tok < -_EPS:
                    need = max(need, -self._tok * 60.0 / self.tpm)
                if need <= _EPS_S:
                    if self.rpm is not None:
                        self._req = max(0.0, self._req - 1.0)
                    self._acquired += 1
                    if waited > 0:
                        self._waits += 1
                        self._wait_s += waited
                    return waited
            self._sleep(need)
            waited += need

    def hold(self, seconds: float) -> None:
        """Start no request of this process for `seconds` (a provider's Retry-After on a
        429: the other episodes wait too instead of being refused in turn)."""
        if not (math.isfinite(seconds) and seconds > 0):
            return
        with self._lock:
            self._hold_until = max(self._hold_until, self._clock() + seconds)

    def charge(self, tokens: int) -> None:
        """Charge the tokens a finished request used (prompt + completion)."""
        if tokens <= 0:
            return
        with self._lock:
            self._tokens += int(tokens)
            if self.tpm is not None:
                self._refill(self._clock())
                self._tok -= float(tokens)

    def stats(self) -> LimiterStats:
        with self._lock:
            return LimiterStats(self._acquired, self._waits, self._wait_s, self._tokens)

    def __repr__(self) -> str:
        return f"RateLimiter(rpm={self.rpm}, tpm={self.tpm}, burst_s={self.burst_s:g})"


_SHARED: dict[tuple[float | None, float | None, float], RateLimiter] = {}
_SHARED_LOCK = threading.Lock()


def _forget_after_fork() -> None:
    """A forked worker process is a new process: its own limiters, a fresh lock."""
    global _SHARED_LOCK
    _SHARED.clear()
    _SHARED_LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


def shared_limiter(
    rpm: float | None, tpm: float | None, burst_s: float = DEFAULT_BURST_S
) -> RateLimiter | None:
    """This process's one limiter for (rpm, tpm, burst_s); None when both are None."""
    if rpm is None and tpm is None:
        return None
    key = (check_rate(rpm, "--rpm"), check_rate(tpm, "--tpm"), float(burst_s))
    with _SHARED_LOCK:
        if key not in _SHARED:
            _SHARED[key] = RateLimiter(rpm, tpm, burst_s=burst_s)
        return _SHARED[key]
