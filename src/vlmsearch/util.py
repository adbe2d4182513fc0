"""Small helpers every layer may use: image digests, the package version, atomic writes.

Kept at the bottom of the layer order (beside `config` and `errors`) so that, e.g., the
calibration file format in `belief` can save itself without importing the study layer.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "JSON_ERRORS",
    "MAX_USER_FILE_BYTES",
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "current_umask",
    "image_digest",
    "package_version",
    "read_json_file",
    "read_user_bytes",
    "read_user_text",
]

#: What `json.loads` raises on hostile input: bad syntax (`JSONDecodeError` is a
#: `ValueError`), an integer beyond Python's digit limit (`ValueError`) or nesting deeper
#: than the recursion limit (`RecursionError`). Every loader of user files catches these.
JSON_ERRORS = (ValueError, RecursionError)


def image_digest(image: np.ndarray, length: int | None = None) -> str:
    """Hex SHA-256 of an image's shape, dtype and pixel bytes (first `length` digits).

    Identical views hash the same whatever their memory layout. The one digest used by the
    response cache key, the target sets, trace records and the replay check.
    """
    img = np.ascontiguousarray(image)
    h = hashlib.sha256(repr((img.shape, str(img.dtype))).encode())
    h.update(img.tobytes())
    out = h.hexdigest()
    return out if length is None else out[:length]


#: The most bytes read from one user-supplied JSON file (calibration, observation model,
#: stop calibration): such files are kilobytes to a few megabytes; parsing 256 MiB of JSON
#: takes a few GiB. Traces, which grow with the grid and the steps, have their own
#: (`records.MAX_TRACE_BYTES`), vocabularies a smaller one.
MAX_USER_FILE_BYTES = 256 * 2**20


def read_user_bytes(
    path: Path | str, what: str, error: type[Exception], *, max_bytes: int = MAX_USER_FILE_BYTES
) -> bytes:
    """The bytes of the user's regular file `path`, or one-line `error`.

    Only a regular file of at most `max_bytes` is read: a folder, a device (``/dev/zero``
    would be read forever), a FIFO (opening it blocks until a writer comes) or a socket is
    refused by its type before it is opened; the file is then opened non-blocking and
    checked again on its descriptor, so a path swapped for a FIFO in between cannot hang
    either. Messages: "<what> <path> does not exist" / "is a folder, not a file" / "is not
    a regular file" / "is larger than N" / "cannot read <what> <path>: <reason>".
    """
    p = Path(path)
    try:
        _check_user_file(os.stat(p), p, what, error, max_bytes)
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
        with os.fdopen(fd, "rb") as fh:
            _check_user_file(os.fstat(fh.fileno()), p, what, error, max_bytes)
            data = fh.read(max_bytes + 1)  # st_size can understate (/proc): one byte past
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or type(exc).__name__}") from None
    if len(data) > max_bytes:
        raise error(f"{what} {p} is larger than {_size(max_bytes)}, the most that is read")
    return data


def read_user_text(
    path: Path | str, what: str, error: type[Exception], *, max_bytes: int = MAX_USER_FILE_BYTES
) -> str:
    """The UTF-8 text of the user's regular file `path` (`read_user_bytes`), or one-line
    `error` (also "<what> <path> is not UTF-8 text")."""
    data = read_user_bytes(path, what, error, max_bytes=max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {Path(path)} is not UTF-8 text (byte {exc.start})") from None


def _check_user_file(
    st: os.stat_result, p: Path, what: str, error: type[Exception], max_bytes: int
) -> None:
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{what} {p} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {p} is not a regular file (a device, FIFO or socket is not read)")
    if st.st_size > max_bytes:
        raise error(f"{what} {p} is larger than {_size(max_bytes)}, the most that is read")


def _size(n: int) -> str:
    return f"{n // 2**20} MiB" if n >= 2**20 and n % 2**20 == 0 else f"{n} bytes"


def read_json_file(path: Path | str, what: str, error: type[Exception]) -> Any:
    """The JSON in the user's file `path` (read by `read_user_text`), or one-line `error`.

    Huge integers and absurd nesting (ValueError, RecursionError) count as unreadable.
    """
    text = read_user_text(path, what, error)
    try:
        return json.loads(text)
    except JSON_ERRORS as exc:
        why = getattr(exc, "msg", None) or type(exc).__name__
        raise error(f"cannot read {what} {Path(path)}: {why}") from None


def package_version() -> str:
    """The installed vlmsearch version (written into result and calibration files)."""
    from vlmsearch import __version__

    return __version__


def current_umask() -> int:
    """The process umask (read from /proc on Linux; elsewhere set and restored at once)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Call `write(tmp_path)` and move the result onto `path` atomically (fsync'ed).

    The file ends up with the mode a plain `open` would give it (0666 less the umask), not
    the 0600 of the temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~current_umask())
        with open(tmp_path, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def atomic_write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")


class CpuGate:
    """One thread at a time through the CPU-bound part of concurrent episodes.

    Episodes in flight in threads of one process (`--concurrency`) spend most of their
    time waiting on the VLM and the rest planning and fusing — Python code under the GIL.
    Left to the GIL, dozens of runnable episode threads hand it over every switch
    interval (5 ms), and with many of them the futex traffic costs as much CPU as the
    work itself (measured: ~30 % of the client's CPU in system time at 64 threads). The
    gate makes them take turns instead: an episode thread holds it (`held`) while it
    computes and lets go (`released`) only while it waits on the network, so the waits
    overlap and the work runs one episode at a time, as it would under the GIL anyway.
    It changes no result (each episode's own order of work is unchanged) and is a no-op
    in a thread that does not hold it (the query pool's threads, serial runs).
    """

    def __init__(self) -> None:
        import threading

        self._lock = threading.Lock()
        self._local = threading.local()

    @contextlib.contextmanager
    def held(self) -> Any:
        """Hold the gate for the block (an episode running in a thread)."""
        with self._lock:
            self._local.held = True
            try:
                yield
            finally:
                self._local.held = False

    @contextlib.contextmanager
    def released(self) -> Any:
        """Let go of the gate for the block (a network wait) if this thread holds it."""
        if not getattr(self._local, "held", False):
            yield
            return
        self._local.held = False
        self._lock.release()
        try:
            yield
        finally:
            self._lock.acquire()
            self._local.held = True


#: The process's gate for episodes in threads (`study.executors.ThreadExecutor`).
CPU_GATE = CpuGate()
