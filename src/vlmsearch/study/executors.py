"""Executors that run independent study tasks: local processes (default) or Ray.

Both yield `(index, result)` pairs as tasks finish (completion order), so the
caller can log each result durably at once; results do not depend on the
executor because every task carries its own seed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Protocol

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry

__all__ = [
    "EXECUTORS",
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "SerialExecutor",
    "make_executor",
]


class Executor(Protocol):
    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]: ...


class SerialExecutor:
    """Run tasks one after another in this process (workers = 1, debugging)."""

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, t in enumerate(tasks):
            yield i, fn(t)


class LocalExecutor:
    """A process pool; keeps at most 2 x workers tasks in flight to bound memory."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError("--workers must be >= 1")

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        if self.workers == 1 or len(tasks) <= 1:
            yield from SerialExecutor().run(fn, tasks)
            return
        with ProcessPoolExecutor(max_workers=self.workers) as pool:
            pending: dict[Any, int] = {}
            it = iter(enumerate(tasks))
            for i, t in it:
                pending[pool.submit(fn, t)] = i
                if len(pending) >= 2 * self.workers:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    yield i, fut.result()
                    nxt = next(it, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt[1])] = nxt[0]


class RayExecutor:
    """Ray tasks: connect to `address` ("auto", "ray://host:10001") or start a local Ray."""

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError(
                "the ray executor needs the optional extra: pip install 'vlmsearch[ray]'"
            ) from None
        self.workers = workers
        self.address = address

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        import ray

        started_here = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if self.address:
                kwargs["address"] = self.address
            elif self.workers:
                kwargs["num_cpus"] = self.workers
            ray.init(**kwargs)
            started_here = True
        try:
            remote = ray.remote(fn)
            refs = {remote.remote(t): i for i, t in enumerate(tasks)}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    yield refs.pop(ref), ray.get(ref)
        finally:
            if started_here:
                ray.shutdown()


def _local(workers: int | None = None, address: str | None = None) -> Executor:
    return LocalExecutor(workers)


def _serial(workers: int | None = None, address: str | None = None) -> Executor:
    return SerialExecutor()


def _ray(workers: int | None = None, address: str | None = None) -> Executor:
    return RayExecutor(workers, address)


#: Executors by name (entry-point group ``vlmsearch.executors``); each factory takes
#: ``workers`` and ``address`` keywords and returns an object with ``run(fn, tasks)``.
EXECUTORS: Registry[Callable[..., Executor]] = Registry("executor", "vlmsearch.executors")
EXECUTORS.register("local", _local)
EXECUTORS.register("serial", _serial)
EXECUTORS.register("ray", _ray)


def make_executor(name: str, *, workers: int | None = None, address: str | None = None) -> Executor:
    """Build a registered executor; an unknown name raises `ConfigError` listing the known."""
    return EXECUTORS[name](workers=workers, address=address)
