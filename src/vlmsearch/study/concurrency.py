"""How a study talks to a remote VLM: episodes in flight, rate limits, declared capabilities.

`ClientLimits` is what travels with each trial task (picklable, no secrets) and never
enters a study's identity: `trials.csv` is the same whatever the concurrency or the rate
limit, because every trial carries its seed and the answers of one step are fused in the
order asked. `concurrency` episodes run in threads of one process (`ThreadExecutor`),
and the queries of one step go out together on this process's query pool
(`query_pool`, as many threads as episodes); the planner is cheap, the VLM round trip is
not. `rpm`/`tpm` are this process's share of the provider's limits (`vlm.client.ratelimit`);
`process_share` divides them among worker processes (local pool, Ray).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.client.ratelimit import check_rate, per_worker_share

__all__ = [
    "MAX_CONCURRENCY",
    "ClientLimits",
    "backend_options",
    "check_concurrency",
    "process_share",
    "query_pool",
]

#: Most episodes one process keeps in flight (`--concurrency`): each is a thread with
#: its beliefs (a few MB), and past a few hundred threads a provider's rate limit, not
#: the number in flight, sets the pace.
MAX_CONCURRENCY = 256


def check_concurrency(n: Any, flag: str = "--concurrency") -> int:
    """`n` as an int in [1, `MAX_CONCURRENCY`], else `ConfigError` (one line)."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CONCURRENCY:
        raise ConfigError(f"{flag} must be an integer in [1, {MAX_CONCURRENCY}], got {n!r}")
    return int(n)


@dataclass(frozen=True)
class ClientLimits:
    """Episodes in flight per process, and the process's requests/tokens per minute."""

    concurrency: int = 1
    rpm: float | None = None
    tpm: float | None = None

    def __post_init__(self) -> None:
        check_concurrency(self.concurrency)
        check_rate(self.rpm, "--rpm")
        check_rate(self.tpm, "--tpm")

    @property
    def limited(self) -> bool:
        return self.rpm is not None or self.tpm is not None


def process_share(limits: ClientLimits, processes: int) -> ClientLimits:
    """`limits` with rpm and tpm split evenly over `processes` worker processes."""
    return ClientLimits(
        limits.concurrency,
        per_worker_share(limits.rpm, processes),
        per_worker_share(limits.tpm, processes),
    )


#: Backends that run in this process: rate limits and --capabilities mean nothing there.
_IN_PROCESS = ("embedded", "embedded-ideal")


def backend_options(kind: str, capabilities: str | None, limits: ClientLimits | None) -> dict:
    """The extra `make_backend` options for a remote backend (capabilities, rpm, tpm).

    `ConfigError` when they are given for an in-process backend (the embedded VLM).
    """
    opts: dict[str, Any] = {}
    if capabilities:
        opts["capabilities"] = capabilities
    if limits is not None and limits.rpm is not None:
        opts["rpm"] = limits.rpm
    if limits is not None and limits.tpm is not None:
        opts["tpm"] = limits.tpm
    if opts and kind in _IN_PROCESS:
        raise ConfigError(
            f"--capabilities, --rpm and --tpm are for remote backends; {kind} runs in-process"
        )
    return opts


_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def _forget_after_fork() -> None:
    """A forked worker has none of its parent's threads: it makes its own pools."""
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


def query_pool(concurrency: int) -> ThreadPoolExecutor | None:
    """This process's pool for the queries of a step (None for a concurrency of 1)."""
    if concurrency <= 1:
        return None
    with _POOLS_LOCK:
        if concurrency not in _POOLS:
            _POOLS[concurrency] = ThreadPoolExecutor(
                max_workers=concurrency, thread_name_prefix="vlmsearch-query"
            )
        return _POOLS[concurrency]
