"""Small helpers every layer may use: image digests, the package version, atomic writes.

Kept at the bottom of the layer order (beside `config` and `errors`) so that, e.g., the
calibration file format in `belief` can save itself without importing the study layer.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "image_digest",
    "package_version",
]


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


def package_version() -> str:
    """The installed vlmsearch version (written into result and calibration files)."""
    from vlmsearch import __version__

    return __version__


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call `write(tmp_path)` and move the result onto `path` atomically (fsync'ed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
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
