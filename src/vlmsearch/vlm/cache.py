"""SQLite response cache: a study rerun replays its VLM answers for free and identically.

`ResponseCache` stores serialized `VLMResponse`s (`put(backend, request, response)`,
`get(backend, request)`) under a SHA-256 key (`request_key`) of everything
that determines an answer: backend name, model, interface, system prompt, prompt,
JSON schema, image bytes and sampling parameters (seed included), and nothing
else (no API key or other credentials: a backend's secrets never reach the key
or the file). `CachedBackend` wraps any backend; with `replay=True` a miss raises
`CacheMissError` without calling the inner backend.

Safe under concurrent processes (WAL journal, busy timeout, one connection per
process). A file that is not ours — not SQLite at all, or a SQLite database with other
tables — is refused with a one-line `ConfigError` and left untouched (`check_cache_file`).
Our own file found damaged is moved aside to `<path>.corrupt` (then `.corrupt.1`, ...) and
a fresh cache started, with a `RuntimeWarning`; a write that still fails (disk full, lock
held too long) warns and is skipped, so the cache never stops a study.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import sqlite3
import stat
import threading
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vlmsearch.errors import ConfigError
from vlmsearch.vlm.base import (
    AttributeQuery,
    Backend,
    Capabilities,
    VLMRequest,
    VLMResponse,
    check_attributes,
    check_interface,
)
from vlmsearch.vlm.cache_codec import (
    capabilities_from_dict,
    capabilities_to_dict,
    request_key,
    response_from_dict,
    response_to_dict,
)
from vlmsearch.vlm.errors import CacheMissError

__all__ = [
    "CACHE_SCHEMA_VERSION",
    "check_cache_file",
]

logger = logging.getLogger(__name__)

CACHE_SCHEMA_VERSION = 1
#: Seconds a writer waits for another process's lock before giving up on one write.
BUSY_TIMEOUT_S = 30.0

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    backend TEXT NOT NULL,
    model TEXT NOT NULL,
    interface TEXT NOT NULL,
    response TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS backends (
    backend TEXT NOT NULL,
    model TEXT NOT NULL,
    capabilities TEXT NOT NULL,
    PRIMARY KEY (backend, model)
);
CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT NOT NULL);
"""

#: The tables a response cache holds; a database with any other table is not ours.
_OUR_TABLES = frozenset({"responses", "backends", "meta"})
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _refuse(path: Path, why: str) -> ConfigError:
    return ConfigError(
        f"{path} is not a vlmsearch response cache ({why}); it was left untouched — "
        "give --cache a new file name"
    )


def _check_tables(conn: sqlite3.Connection, path: Path) -> None:
    """Raise `ConfigError` unless the database behind `conn` is empty or one of our caches."""
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not tables:
        return
    foreign = sorted(tables - _OUR_TABLES)
    if foreign:
        raise _refuse(path, f"a SQLite database with table(s) {', '.join(foreign[:3])}")
    keys = set() if "meta" not in tables else {r[0] for r in conn.execute("SELECT k FROM meta")}
    if "schema_version" not in keys:
        raise _refuse(path, "a SQLite database without our schema marker")


def _check_regular(p: Path) -> None:
    """A FIFO would block the open below and a device is no database: refuse both unread."""
    try:
        mode = os.stat(p).st_mode
    except OSError:
        return  # missing (a new cache) or unreadable: the open says which
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        raise ConfigError(
            f"response cache {p} is not a regular file (a FIFO or device is not read)"
        )


def check_cache_file(path: str | os.PathLike[str]) -> None:
    """Raise a one-line `ConfigError` unless `path` is missing, empty or a response cache.

    Reads only: a file that is not ours is never renamed, changed or given our tables.
    A SQLite file too damaged to read passes (it may be ours; `ResponseCache` recovers it).
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"cache path {p} is a folder, not a file")
    _check_regular(p)
    try:
        with open(p, "rb") as fh:
            head = fh.read(len(_SQLITE_MAGIC))
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ConfigError(f"cannot read response cache {p}: {exc.strerror or exc}") from None
    if not head:
        return  # an empty file: SQLite makes a new database of it
    if head != _SQLITE_MAGIC:
        raise _refuse(p, "not a SQLite file")
    try:
        conn = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error:
        return
    try:
        _check_tables(conn, p)
    except sqlite3.Error:
        return
    finally:
        conn.close()


def _is_corruption(exc: sqlite3.DatabaseError) -> bool:
    # OperationalError (locked, busy, disk I/O) is a DatabaseError too, but not corruption.
    return not isinstance(exc, sqlite3.OperationalError) or "malformed" in str(exc)


class ResponseCache:
    """A response cache in one SQLite file (created with its folders when missing).

    `hits` and `misses` count this instance's lookups. Usable from several threads
    (calls are serialized) and processes (each opens its own connection).
    """

    def __init__(self, path: str | os.PathLike[str], *, timeout: float = BUSY_TIMEOUT_S) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ConfigError(f"cache path {self.path} is a folder, not a file")
        self.timeout = timeout
        self.hits = 0
        self.misses = 0
        self._lock = threading.RLock()
        self._conn: sqlite3.Connection | None = None
        self._pid = -1
        try:
            self._connection()
        except (sqlite3.OperationalError, OSError) as exc:  # an unwritable folder or file
            msg = getattr(exc, "strerror", None) or str(exc)
            raise ConfigError(f"cannot open response cache {self.path}: {msg}") from None

    def __repr__(self) -> str:
        return f"ResponseCache({str(self.path)!r}, hits={self.hits}, misses={self.misses})"

    # connection management ---------------------------------------------------------------

    def _open(self, *, verify: bool = False, ours: bool = False) -> sqlite3.Connection:
        """Connect (creating the file and our tables); `ours`: the file was ours before."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists():
            logger.info("creating response cache %s", self.path)
        elif not ours:
            _check_regular(self.path)
            with open(self.path, "rb") as fh:
                head = fh.read(len(_SQLITE_MAGIC))
            if head and head != _SQLITE_MAGIC:
                raise _refuse(self.path, "not a SQLite file")
        conn = sqlite3.connect(self.path, timeout=self.timeout, check_same_thread=False)
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(self.timeout * 1000)}")
            if not ours:
                _check_tables(conn, self.path)
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = NORMAL")
            with conn:
                conn.executescript(_SCHEMA)
                conn.execute(
                    "INSERT OR IGNORE INTO meta (k, v) VALUES ('schema_version', ?)",
                    (str(CACHE_SCHEMA_VERSION),),
                )
            conn.execute("SELECT count(*) FROM responses LIMIT 1").fetchone()
            if verify:
                status = conn.execute("PRAGMA quick_check").fetchone()[0]
                if status != "ok":
                    raise sqlite3.DatabaseError(f"database disk image is malformed: {status}")
        except BaseException:
            conn.close()
            raise
        return conn

    def _connection(self) -> sqlite3.Connection:
        with self._lock:
            if self._conn is None or self._pid != os.getpid():
                # A connection must not cross fork(): each process opens its own.
                try:
                    self._conn = self._open()
                except sqlite3.DatabaseError as exc:
                    if not _is_corruption(exc):
                        raise
                    self._recreate(exc)
                self._pid = os.getpid()
            assert self._conn is not None
            return self._conn

    def _recreate(self, exc: BaseException) -> None:
        if self._conn is not None and self._pid == os.getpid():
            with contextlib.suppress(sqlite3.Error):
                self._conn.close()
        self._conn = None
        try:  # another process may have replaced the file already
            self._conn = self._open(verify=True, ours=True)
            self._pid = os.getpid()
            return
        except sqlite3.DatabaseError as again:
            if not _is_corruption(again):
                raise
        aside = self.path.with_name(self.path.name + ".corrupt")
        n = 0
        while aside.exists():  # never overwrite an earlier one
            n += 1
            aside = self.path.with_name(f"{self.path.name}.corrupt.{n}")
        warnings.warn(
            f"response cache {self.path} is unreadable ({exc}); moved it to {aside.name} "
            "and started an empty cache",
            RuntimeWarning,
            stacklevel=3,
        )
        for suffix in ("-wal", "-shm"):
            with contextlib.suppress(FileNotFoundError):
                self.path.with_name(self.path.name + suffix).unlink()
        with contextlib.suppress(FileNotFoundError):  # another process moved it first
            os.replace(self.path, aside)
        self._conn = self._open(ours=True)
        self._pid = os.getpid()

    def _run(self, fn: Any) -> Any:
        """Run fn(conn); on corruption recreate the file once and retry."""
        with self._lock:
            try:
                return fn(self._connection())
            except sqlite3.DatabaseError as exc:
                if not _is_corruption(exc):
                    raise
                self._recreate(exc)
                return fn(self._connection())

    def close(self) -> None:
        with self._lock:
            if self._conn is not None and self._pid == os.getpid():
                self._conn.close()
            self._conn = None

    def __enter__(self) -> ResponseCache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:  # picklable for process pools: reopen there
        return {"path": self.path, "timeout": self.timeout}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"], timeout=state["timeout"])  # type: ignore[misc]

    # the cache ---------------------------------------------------------------------------

    def get(self, backend: Any, request: VLMRequest) -> VLMResponse | None:
        """The cached answer of `backend` (anything with .name and .model) to `request`, or None."""
        return self.get_by_key(request_key(backend.name, backend.model, request))

    def put(self, backend: Any, request: VLMRequest, response: VLMResponse) -> None:
        """Store `backend`'s `response` to `request` (replacing any older entry)."""
        self.put_by_key(
            request_key(backend.name, backend.model, request),
            response,
            backend=backend.name,
            model=backend.model,
            interface=request.interface,
            capabilities=getattr(backend, "capabilities", None),
        )

    def get_by_key(self, key: str) -> VLMResponse | None:
        """The cached response under `key` (marked `cached=True`), or None; counts hit/miss."""
        try:
            row = self._run(
                lambda c: c.execute(
                    "SELECT response FROM responses WHERE key = ?", (key,)
                ).fetchone()
            )
        except sqlite3.OperationalError as exc:
            warnings.warn(
                f"response cache read failed ({exc}); treating as a miss",
                RuntimeWarning,
                stacklevel=2,
            )
            row = None
        if row is not None:
            try:
                resp = response_from_dict(json.loads(row[0]), cached=True)
            except (ValueError, KeyError, TypeError):
                row = None  # an unreadable entry is a miss; the next put replaces it
        if row is None:
            self.misses += 1
            return None
        self.hits += 1
        return resp

    def put_by_key(
        self,
        key: str,
        response: VLMResponse,
        *,
        backend: str = "",
        model: str = "",
        interface: str = "",
        capabilities: Capabilities | None = None,
    ) -> None:
        """Store `response` under `key` (replacing any older entry)."""
        text = json.dumps(response_to_dict(response))

        def write(c: sqlite3.Connection) -> None:
            with c:
                c.execute(
                    "INSERT OR REPLACE INTO responses (key, backend, model, interface, response, "
                    "created) VALUES (?, ?, ?, ?, ?, ?)",
                    (key, backend, model, interface, text, time.time()),
                )
                if capabilities is not None:
                    c.execute(
                        "INSERT OR REPLACE INTO backends (backend, model, capabilities) "
                        "VALUES (?, ?, ?)",
                        (backend, model, json.dumps(capabilities_to_dict(capabilities))),
                    )

        try:
            self._run(write)
        except sqlite3.OperationalError as exc:
            warnings.warn(f"response cache write skipped ({exc})", RuntimeWarning, stacklevel=2)

    def __len__(self) -> int:
        return int(self._run(lambda c: c.execute("SELECT count(*) FROM responses").fetchone()[0]))

    def __contains__(self, key: object) -> bool:
        row = self._run(
            lambda c: c.execute("SELECT 1 FROM responses WHERE key = ?", (key,)).fetchone()
        )
        return row is not None

    def recorded_backends(self) -> dict[tuple[str, str], Capabilities]:
        """(backend, model) -> capabilities of every backend that wrote to this cache."""
        rows = self._run(
            lambda c: c.execute("SELECT backend, model, capabilities FROM backends").fetchall()
        )
        return {(b, m): capabilities_from_dict(json.loads(caps)) for b, m, caps in rows}


class CachedBackend:
    """A `Backend` that answers from a `ResponseCache` and records what it had to ask.

    `replay=True` never calls the inner backend (which may then be None): a miss
    raises `CacheMissError`. Without an inner backend, `name`/`model` (and the
    capabilities) come from the arguments or, if the cache was written by exactly
    one backend, from the cache itself.
    """

    def __init__(
        self,
        backend: Backend | None,
        cache: ResponseCache | str | os.PathLike[str],
        *,
        replay: bool = False,
        name: str | None = None,
        model: str | None = None,
        capabilities: Capabilities | None = None,
    ) -> None:
        self.backend = backend
        self.cache = cache if isinstance(cache, ResponseCache) else ResponseCache(cache)
        self.replay = replay
        if backend is None:
            if not replay:
                raise ConfigError("a CachedBackend without an inner backend must be in replay mode")
            recorded = self.cache.recorded_backends()
            if name is None or model is None:
                if len(recorded) != 1:
                    raise ConfigError(
                        "replay without a backend needs name= and model= (the cache holds "
                        f"{len(recorded)} backends)"
                    )
                (rec_name, rec_model), rec_caps = next(iter(recorded.items()))
                name, model = name or rec_name, model or rec_model
                capabilities = capabilities or rec_caps
            self.name = name
            self.model = model
            self.capabilities = (
                capabilities
                or recorded.get((name, model))
                or Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)
            )
        else:
            self.name = name or backend.name
            self.model = model or backend.model
            self.capabilities = capabilities or backend.capabilities

    def __repr__(self) -> str:
        mode = "replay" if self.replay else "record"
        return f"CachedBackend({self.name}/{self.model}, {mode}, {self.cache!r})"

    def check_interface(self, interface: str) -> None:
        """The inner backend's `check_interface` (a replay answers whatever was recorded)."""
        if self.backend is not None and not self.replay:
            check_interface(self.backend, interface)

    def check_attributes(self, attributes: Sequence[AttributeQuery]) -> None:
        """The inner backend's `check_attributes` (a replay answers whatever was recorded)."""
        if self.backend is not None and not self.replay:
            check_attributes(self.backend, attributes)

    def complete(self, request: VLMRequest) -> VLMResponse:
        key = request_key(self.name, self.model, request)
        hit = self.cache.get_by_key(key)
        if hit is not None:
            return hit
        if self.replay or self.backend is None:
            raise CacheMissError(
                f"replay: no cached {request.interface or 'chat'} answer for this request "
                f"({self.name}/{self.model}, key {key[:12]})"
            )
        response = self.backend.complete(request)
        self.cache.put_by_key(
            key,
            response,
            backend=self.name,
            model=self.model,
            interface=request.interface,
            capabilities=self.capabilities,
        )
        return dataclasses.replace(response, cached=False)
