"""Crash-safe study results: atomic file writes and an append-only trial log.

A study directory holds `config.json` (what was asked), `trials.jsonl` (one
JSON object per finished trial, appended and fsync'ed), and tables derived
from it (`trials.csv`, `summary.csv`, ...), each written atomically (temp
file + `os.replace`). A run killed at any point — even by SIGKILL mid-line —
resumes from the log: a torn last line is cut off on open, finished trials are
skipped, none is duplicated.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from vlmsearch.config import Preset
from vlmsearch.errors import VlmsearchError
from vlmsearch.util import atomic_write, atomic_write_json, atomic_write_text

__all__ = [
    "StudyError",
    "TrialLog",
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "check_or_write_config",
    "normalise_preset",
]


class StudyError(VlmsearchError, ValueError):
    """A study cannot run as asked (e.g. its output folder holds a different study)."""


def normalise_preset(config: dict[str, Any]) -> dict[str, Any]:
    """`config` with its stored ``preset`` completed by the fields added since it was written.

    A preset written before a field existed (e.g. `Preset.vlm`, `SensorConfig.image_radius`)
    reads back with that field's default, so an old study folder with the same settings
    still compares equal. A preset that no longer parses is left as stored (and differs).
    """
    stored = config.get("preset")
    if isinstance(stored, Mapping):
        try:
            full = Preset.from_dict(dict(stored)).to_dict()
        except VlmsearchError:
            return config
        config = {**config, "preset": json.loads(json.dumps(full))}
    return config


def check_or_write_config(
    out_dir: Path,
    config: Mapping[str, Any],
    *,
    key_fields: Iterable[str],
    normalise: Callable[[dict[str, Any]], dict[str, Any]] | None = normalise_preset,
) -> bool:
    """Write `config.json`, or check that an existing one describes the same study.

    Returns True when resuming. Only `key_fields` must agree (others, such as
    timestamps or the package version, may differ between the runs). The stored
    config passes through `normalise` first (default: `normalise_preset`), so that
    fields added to the package since it was written take their defaults.
    """
    path = Path(out_dir) / "config.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise StudyError(
                f"{path} is unreadable ({exc}); remove it or choose another --out"
            ) from None
        if normalise is not None and isinstance(old, dict):
            old = normalise(old)
        fields = list(key_fields)
        norm = json.loads(json.dumps(dict(config), default=str))
        diff = [_differs(k, old.get(k), norm.get(k)) for k in fields if old.get(k) != norm.get(k)]
        if diff:
            raise StudyError(
                f"{out_dir} holds a different study (differs in {'; '.join(diff)}); "
                "use another --out or remove the folder"
            )
        return True
    atomic_write_json(path, dict(config))
    return False


def _differs(key: str, old: Any, new: Any, limit: int = 3) -> str:
    """`key`, and for a preset the fields that differ: ``preset: sensor.radius 1 -> 0``."""
    if key != "preset" or not (isinstance(old, Mapping) and isinstance(new, Mapping)):
        return key
    leaves = []
    for section in dict.fromkeys([*old, *new]):
        a, b = old.get(section), new.get(section)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            leaves += [
                f"{section}.{f} {a.get(f)!r} -> {b.get(f)!r}"
                for f in dict.fromkeys([*a, *b])
                if a.get(f) != b.get(f)
            ]
        elif a != b:
            leaves.append(f"{section} {a!r} -> {b!r}")
    more = f", +{len(leaves) - limit} more" if len(leaves) > limit else ""
    return f"preset: {', '.join(leaves[:limit])}{more}" if leaves else key


class TrialLog:
    """Append-only JSON-lines log of finished trials, keyed by `key_fields`."""

    def __init__(self, path: Path, key_fields: tuple[str, ...]) -> None:
        self.path = Path(path)
        self.key_fields = key_fields
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._records: dict[tuple[Any, ...], dict[str, Any]] = {}
        self._load()

    def _key(self, record: Mapping[str, Any]) -> tuple[Any, ...]:
        return tuple(record[k] for k in self.key_fields)

    def _load(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # torn last line from a killed run: cut it off
            warnings.warn(
                f"{self.path}: dropping an incomplete last record", RuntimeWarning, stacklevel=3
            )
            with open(self.path, "r+b") as fh:
                fh.truncate(end)
            data = data[:end]
        for n, line in enumerate(data.splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                raise StudyError(
                    f"{self.path}:{n} is corrupt; remove the line or the file"
                ) from None
            self._records.setdefault(self._key(rec), rec)

    def __contains__(self, key: tuple[Any, ...]) -> bool:
        return key in self._records

    def __len__(self) -> int:
        return len(self._records)

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one finished trial durably (write + flush + fsync). Duplicates are ignored."""
        key = self._key(record)
        if key in self._records:
            return
        line = json.dumps(dict(record), sort_keys=True, default=_json_default) + "\n"
        with open(self.path, "ab") as fh:
            fh.write(line.encode("utf-8"))
            fh.flush()
            os.fsync(fh.fileno())
        self._records[key] = json.loads(line)

    def records(self) -> list[dict[str, Any]]:
        return list(self._records.values())


def _json_default(obj: Any) -> Any:
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover
        pass
    return str(obj)
