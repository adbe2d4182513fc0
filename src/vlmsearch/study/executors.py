"""Executors that run independent study tasks: local processes (default), threads, or Ray.

`ThreadExecutor` keeps N tasks in flight in threads of this process: the executor for a
remote VLM (`--concurrency N`), where an episode waits on round trips, not on the CPU.

Both yield `(index, result)` pairs as tasks finish (completion order), so the
caller can log each result durably at once; results do not depend on the
executor because every task carries its own seed.

Local pool workers die with the process that started them (`die_with_parent`: the
kernel's parent-death signal on Linux, and a watchdog thread everywhere), so a `kill -9`
of a study leaves no orphan behind holding CPU or the folder's lock. A Ray `address` is
probed with a short TCP connect first, so an unreachable cluster is a one-line error
instead of `ray.init` retrying for minutes.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry

__all__ = [
    "EXECUTORS",
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "SerialExecutor",
    "ThreadExecutor",
    "die_with_parent",
    "make_executor",
    "probe_ray_address",
]

#: Seconds to wait for a TCP connection to a Ray cluster's address before giving up.
RAY_CONNECT_TIMEOUT_S = 5.0
#: How often a pool worker's watchdog checks that the parent is still there (seconds).
WATCHDOG_INTERVAL_S = 0.5
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _alive(pid: int) -> bool:
    """Whether `pid` is a live process (a zombie, killed but not yet reaped, is not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError, IndexError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] != "Z"
    return True


def die_with_parent(parent: int) -> None:
    """Pool initializer: end this worker process when the process `parent` dies.

    It first closes the study-lock fds the worker inherited (`store.release_inherited_locks`).

    On Linux the kernel sends SIGKILL when the parent goes (``prctl(PR_SET_PDEATHSIG)``);
    everywhere a daemon thread checks every `WATCHDOG_INTERVAL_S` whether this process was
    reparented or `parent` is gone, and exits at once if so.
    """
    from vlmsearch.study.store import release_inherited_locks

    release_inherited_locks()  # the run's folder lock ends with the run, not its workers
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    ppid = os.getppid()

    def watch() -> None:
        while True:
            if os.getppid() != ppid or not _alive(parent):
                os._exit(1)
            time.sleep(WATCHDOG_INTERVAL_S)

    if not _alive(parent):  # it died before the signal was armed
        os._exit(1)
    threading.Thread(target=watch, name="vlmsearch-parent-watchdog", daemon=True).start()


def pool_context() -> Any:
    """The multiprocessing context of the pools: the platform's default (fork on Linux),
    unless this process holds an OpenGL context — the 3D engine loaded (MiniWorld's pyglet
    opens a headless EGL context at import, e.g. when a study checks its 3D setting before
    the trials). A forked child cannot use a parent's GL context: it hangs at its first
    render. Then forkserver: its server process starts clean and forks the workers."""
    import multiprocessing

    if "pyglet.gl" in sys.modules:
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context()


class Executor(Protocol):
    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]: ...


class SerialExecutor:
    """Run tasks one after another in this process (workers = 1, debugging)."""

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, t in enumerate(tasks):
            yield i, fn(t)


class LocalExecutor:
    """A process pool; keeps at most 2 x workers tasks in flight to bound memory.

    With `concurrency` > 1 each of the `workers` processes runs that many tasks at once in
    threads (`--workers W --concurrency N`: W x N episodes in flight, for a remote VLM on a
    machine whose one core cannot plan and talk fast enough), drawing the next task from a
    shared queue as one finishes.
    """

    def __init__(self, workers: int | None = None, concurrency: int = 1) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError("--workers must be >= 1")
        self.concurrency = concurrency

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        workers = min(self.workers, len(tasks))  # never more processes than tasks
        if self.concurrency > 1 and workers > 1:
            yield from _threaded_processes(fn, tasks, workers, self.concurrency)
            return
        if workers <= 1:
            yield from ThreadExecutor(self.concurrency).run(fn, tasks)
            return
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=pool_context(),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            yield from _bounded(pool, fn, tasks, 2 * workers)


class ThreadExecutor:
    """Run tasks in `concurrency` threads of this process, at most that many in flight
    (so memory holds `concurrency` episodes, not all); yields in completion order."""

    def __init__(self, concurrency: int) -> None:
        from vlmsearch.study.concurrency import check_concurrency

        self.concurrency = check_concurrency(concurrency)

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        n = min(self.concurrency, len(tasks))
        if n <= 1:
            yield from SerialExecutor().run(fn, tasks)
            return
        with ThreadPoolExecutor(max_workers=n, thread_name_prefix="vlmsearch-episode") as pool:
            yield from _bounded(pool, _gated(fn), tasks, n)


def _bounded(
    pool: Any, fn: Callable[[Any], Any], tasks: Sequence[Any], limit: int
) -> Iterator[tuple[int, Any]]:
    """Run `tasks` on `pool` with at most `limit` in flight; yield (index, result) in
    completion order. An error or a closed generator starts nothing new."""
    pending: dict[Any, int] = {}
    it = iter(enumerate(tasks))
    for i, t in it:
        pending[pool.submit(fn, t)] = i
        if len(pending) >= limit:
            break
    try:
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                yield i, fut.result()
                nxt = next(it, None)
                if nxt is not None:
                    pending[pool.submit(fn, nxt[1])] = nxt[0]
    finally:
        for fut in pending:
            fut.cancel()


def _gated(fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """`fn` holding the process's `util.CPU_GATE` except while it waits on the VLM."""
    from vlmsearch.util import CPU_GATE

    def run(task: Any) -> Any:
        with CPU_GATE.held():
            return fn(task)

    return run


def _picklable(exc: BaseException) -> BaseException:
    import pickle

    try:
        pickle.dumps(exc)
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


def _threaded_worker(
    parent: int,
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    concurrency: int,
    todo: Any,
    results: Any,
) -> None:
    """One worker process of `_threaded_processes`: `concurrency` threads pull task indices
    from `todo` (None: stop) and put ("ok", i, result) or ("error", i, exc) on `results`."""
    die_with_parent(parent)
    gated = _gated(fn)

    def loop() -> None:
        while (i := todo.get()) is not None:
            try:
                results.put(("ok", i, gated(tasks[i])))
            except BaseException as exc:
                results.put(("error", i, _picklable(exc)))
                return

    threads = [threading.Thread(target=loop, daemon=True) for _ in range(concurrency)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    results.put(("done", -1, None))


def _threaded_processes(
    fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int, concurrency: int
) -> Iterator[tuple[int, Any]]:
    import queue

    ctx = pool_context()
    todo, results = ctx.Queue(), ctx.Queue()
    # indices go out as results come back (2 per thread ahead), not all at once: a study
    # of 10^8 tasks would otherwise queue 10^8 of them before the first one ran
    ahead = iter(range(len(tasks)))
    stopped = False

    def feed(n: int) -> None:
        nonlocal stopped
        for _ in range(n):
            i = next(ahead, None)
            if i is not None:
                todo.put(i)
            elif not stopped:  # every thread stops after the last task
                stopped = True
                for _ in range(workers * concurrency):
                    todo.put(None)

    feed(2 * workers * concurrency)
    args = (os.getpid(), fn, tasks, concurrency, todo, results)
    procs = [ctx.Process(target=_threaded_worker, args=args, daemon=True) for _ in range(workers)]
    for p in procs:
        p.start()
    finished = 0
    try:
        while finished < workers:
            try:
                kind, i, value = results.get(timeout=1.0)
            except queue.Empty:
                if any(p.exitcode not in (None, 0) for p in procs):
                    raise RuntimeError("a worker process died before its tasks were done") from None
                continue
            if kind == "ok":
                feed(1)
                yield i, value
            elif kind == "error":
                raise value
            else:
                finished += 1
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(5)


def probe_ray_address(address: str | None, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """`ConfigError` unless a TCP connection to `address` opens within `timeout` seconds.

    ``host:port`` (a cluster's GCS) and ``ray://host:port`` (Ray Client) are probed; None
    (start a local Ray), "auto" and "local" are left to Ray, which fails fast on them.
    """
    if address is None or address.strip().lower() in ("auto", "local", ""):
        return
    where = address.strip().removeprefix("ray://").rstrip("/")
    host, sep, port_text = where.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ConfigError(
            f"--address {address!r}: give host:port, ray://host:port or auto"
        ) from None
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout):
            pass
    except TimeoutError:
        raise ConfigError(
            f"cannot reach the Ray cluster at {address} (no answer within {timeout:g} s); "
            "check --address or start it with `ray start --head`"
        ) from None
    except OSError as exc:
        raise ConfigError(
            f"cannot reach the Ray cluster at {address} ({exc.strerror or exc}); "
            "check --address or start it with `ray start --head`"
        ) from None


class RayExecutor:
    """Ray tasks: connect to `address` ("auto", "ray://host:10001") or start a local Ray.

    An `address` of a host and port is probed at construction (`probe_ray_address`), so
    an unreachable cluster fails before any work, within `connect_timeout` seconds.
    """

    def __init__(
        self,
        workers: int | None = None,
        address: str | None = None,
        *,
        connect_timeout: float = RAY_CONNECT_TIMEOUT_S,
    ) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError(
                "the ray executor needs the optional extra: pip install 'vlmsearch[ray]'"
            ) from None
        probe_ray_address(address, connect_timeout)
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
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ConfigError(
                    f"ray could not start or connect ({type(exc).__name__}: "
                    f"{' '.join(str(exc).split())[:200]})"
                ) from None
            started_here = True
        try:
            remote = ray.remote(fn)
            # at most 2 per CPU of the cluster in flight, like the local pool: submitting
            # every task at once held all of them (10^8 for --trials 100000000) in Ray
            limit = 2 * max(int(ray.cluster_resources().get("CPU", 1)), 1)
            it = iter(enumerate(tasks))
            refs = {remote.remote(t): i for i, t in itertools.islice(it, limit)}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    yield refs.pop(ref), ray.get(ref)
                    nxt = next(it, None)
                    if nxt is not None:
                        refs[remote.remote(nxt[1])] = nxt[0]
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


def make_executor(
    name: str,
    *,
    workers: int | None = None,
    address: str | None = None,
    concurrency: int = 1,
) -> Executor:
    """Build a registered executor; an unknown name raises `ConfigError` listing the known.

    `concurrency` > 1 (episodes in flight per process, for remote VLMs) makes the
    ``local`` executor a `ThreadExecutor` in this process, or with ``workers`` > 1 that many
    processes of `concurrency` threads each; it cannot be combined with the ``serial`` and
    ``ray`` executors (`ConfigError`).
    """
    from vlmsearch.study.concurrency import check_concurrency

    concurrency = check_concurrency(concurrency)
    factory = EXECUTORS[name]
    if concurrency == 1:
        return factory(workers=workers, address=address)
    if name != "local":
        raise ConfigError(
            f"--concurrency runs episodes in threads of one process; the {name} executor "
            "runs one at a time per worker (use --executor local, or --workers for Ray)"
        )
    if workers is not None and workers > 1:
        return LocalExecutor(workers, concurrency)  # W processes x N threads
    return ThreadExecutor(concurrency)
