"""Thread-safe request, token and cost counters of one remote backend (`UsageMeter`)."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from vlmsearch.vlm.base import Usage
from vlmsearch.vlm.pricing import Pricing

__all__ = ["UsageMeter", "UsageSnapshot"]


@dataclass(frozen=True)
class UsageSnapshot:
    """A consistent copy of a `UsageMeter`'s counters."""

    requests: int = 0
    attempts: int = 0
    retries: int = 0
    failures: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = None


class UsageMeter:
    """Thread-safe request, token and cost counters of one backend.

    `requests` counts answered calls, `attempts` every HTTP try (so
    `retries = attempts - requests - failures`), `failures` calls that ended in
    `BackendError`. Cost is None when no price is known for the model.
    """

    def __init__(self, pricing: Pricing | None = None) -> None:
        self.pricing = pricing
        self._lock = threading.Lock()
        self._requests = self._attempts = self._failures = 0
        self._prompt = self._completion = 0

    def record_attempt(self) -> None:
        with self._lock:
            self._attempts += 1

    def record_failure(self) -> None:
        with self._lock:
            self._failures += 1

    def record(self, usage: Usage) -> None:
        with self._lock:
            self._requests += 1
            self._prompt += usage.prompt_tokens
            self._completion += usage.completion_tokens

    def snapshot(self) -> UsageSnapshot:
        with self._lock:
            pricing = self.pricing
            cost = None if pricing is None else pricing.cost(self._prompt, self._completion)
            return UsageSnapshot(
                requests=self._requests,
                attempts=self._attempts,
                retries=self._attempts - self._requests - self._failures,
                failures=self._failures,
                prompt_tokens=self._prompt,
                completion_tokens=self._completion,
                cost_usd=cost,
            )

    def reset(self) -> None:
        with self._lock:
            self._requests = self._attempts = self._failures = 0
            self._prompt = self._completion = 0

    def __getstate__(self) -> dict[str, Any]:
        with self._lock:
            state = self.__dict__.copy()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        s = self.snapshot()
        return (
            f"UsageMeter(requests={s.requests}, retries={s.retries}, failures={s.failures}, "
            f"prompt_tokens={s.prompt_tokens}, completion_tokens={s.completion_tokens}, "
            f"cost_usd={s.cost_usd})"
        )
