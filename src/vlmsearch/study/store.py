"""Crash-safe study results: atomic file writes, an append-only trial log, a folder lock.

A study directory holds `config.json` (what was asked), `trials.jsonl` (one
JSON object per finished trial, appended and fsync'ed), and tables derived
from it (`trials.csv`, `summary.csv`, ...), each written atomically (temp
file + `os.replace`). A run killed at any point — even by SIGKILL mid-line —
resumes from the log: a torn last line is cut off on open, finished trials are
skipped, none is duplicated.

A folder holds one study kind (config.json's ``study``: search, sweep, interface, stop,
team), and one run at a time: `study_lock` holds an exclusive `flock` on
``<folder>/.lock`` for the run, so a second run into the same folder stops at once instead
of repeating every trial. The kernel drops the lock when the process dies, however it
dies. A run that fails before its first result removes what it created (config.json, the
lock, the folder), so the corrected rerun is not refused as "a different study".
"""

from __future__ import annotations

import contextlib
import json
import os
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from vlmsearch.config import Preset
from vlmsearch.errors import VlmsearchError
from vlmsearch.util import JSON_ERRORS, atomic_write_json

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX (Windows): studies run unlocked
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "LOCK_NAME",
    "StudyError",
    "TrialLog",
    "check_or_write_config",
    "check_study_kind",
    "have_pyarrow",
    "identity",
    "normalise_preset",
    "read_config",
    "study_lock",
]

#: The lock file `study_lock` holds in a study folder.
LOCK_NAME = ".lock"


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


#: The field, of a config and of its preset, that counts a folder's trials: how many it
#: holds, not what they are, so it is no part of the study's identity.
COUNT = "trials"


def identity(setting: Mapping[str, Any]) -> dict[str, Any]:
    """`setting` (a config, a preset dict or a stop certificate's setting) without the trial
    count, at its top and in its ``preset``: what two runs must agree on to share a folder
    or a certificate. A run with more trials extends a folder; a certificate holds for any."""
    out = {k: v for k, v in setting.items() if k != COUNT}
    preset = out.get("preset")
    if isinstance(preset, Mapping):
        out["preset"] = {k: v for k, v in preset.items() if k != COUNT}
    return out


#: The study locks this process holds: fd -> (st_dev, st_ino) of the lock file.
_HELD_LOCKS: dict[int, tuple[int, int]] = {}


def release_inherited_locks() -> None:
    """In a forked worker: close the study-lock fds inherited from the run (pool initializer).

    A forked process shares the run's open lock file and with it the `flock`: after the
    run is killed (kill -9), its orphaned workers would hold the folder until the last of
    them exits, and a resume started at once is refused. Closing the inherited fds leaves
    the lock with the run's own process only. An fd is closed only if it still names the
    same lock file (device and inode), so a worker that was not forked closes nothing.
    """
    for fd, ident in list(_HELD_LOCKS.items()):
        try:
            st = os.fstat(fd)
        except OSError:
            continue
        if (st.st_dev, st.st_ino) == ident:
            with contextlib.suppress(OSError):
                os.close(fd)
    _HELD_LOCKS.clear()


@contextlib.contextmanager
def study_lock(out_dir: Path | str) -> Iterator[Path]:
    """Hold an exclusive lock on `out_dir` for the body; `StudyError` if another run has it.

    Non-blocking: the second of two runs into one folder fails at once (one line, exit 2
    on the command line) rather than waiting or repeating the first one's trials.
    """
    out = Path(out_dir)
    made = _missing_parents(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    had = {p.name for p in out.iterdir()}
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    locked = False
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StudyError(
                    f"another vlmsearch run is using {out} (it holds {path}); wait for it to "
                    "finish or choose another --out"
                ) from None
        locked = True
        st = os.fstat(fd)
        _HELD_LOCKS[fd] = (st.st_dev, st.st_ino)
        try:  # nothing is written: a refused run leaves the folder exactly as it was
            yield path
        except BaseException:
            _undo_empty_start(out, had, made)
            raise
        finally:
            _HELD_LOCKS.pop(fd, None)
            if fcntl is not None:  # explicit: forked workers share the open file
                fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
        if not locked:  # refused: a lock file (and folders) this run made go again
            _undo_empty_start(out, had, made)


#: What a study run writes before its first result (removed again if the run fails there).
_START_FILES = frozenset({LOCK_NAME, "config.json", "trials.jsonl"})


def _missing_parents(out: Path) -> list[Path]:
    """`out` and its ancestors that do not exist yet, deepest first."""
    missing = []
    for p in (out, *out.parents):
        if p.exists():
            break
        missing.append(p)
    return missing


def _undo_empty_start(out: Path, had: set[str], made: list[Path]) -> None:
    """Remove what this run created when it failed before any result was written.

    A run that fails validation inside its lock (a setting only the first episode can
    check) would otherwise leave `config.json` behind, and the corrected rerun would be
    refused as "a different study". Only files this run created go, and only when
    nothing else was added (no trial logged); folders it created go when empty.
    """
    try:
        new = {p.name for p in out.iterdir()} - had
        if not new <= _START_FILES:
            return
        log = out / "trials.jsonl"
        if "trials.jsonl" in new and log.stat().st_size:
            return
        for name in new:
            (out / name).unlink(missing_ok=True)
        if LOCK_NAME not in had:
            (out / LOCK_NAME).unlink(missing_ok=True)
        for folder in made:
            folder.rmdir()  # OSError when not empty: then it stays
    except OSError:
        return


def have_pyarrow(instead: str | None = None) -> bool:
    """Whether pyarrow is importable; if not and `instead` says what happens, warn once."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        if instead is not None:
            warnings.warn(
                f"pyarrow is not installed: {instead} (pip install 'vlmsearch[parquet]')",
                RuntimeWarning,
                stacklevel=2,
            )
        return False
    return True


def read_config(out_dir: Path | str) -> dict[str, Any] | None:
    """The folder's config.json as a dict, None when there is none; `StudyError` if unreadable."""
    path = Path(out_dir) / "config.json"
    if not path.exists():
        return None
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise StudyError(
            f"{path} is unreadable ({type(exc).__name__}); remove it or choose another --out"
        ) from None
    if not isinstance(old, dict):
        raise StudyError(f"{path} is not a study configuration; remove it or choose another --out")
    return old


def check_study_kind(out_dir: Path | str, study: str) -> None:
    """`StudyError` when `out_dir` already holds a study of another kind than `study`."""
    old = read_config(out_dir)
    kind = None if old is None else old.get("study")
    if kind is not None and kind != study:
        raise StudyError(
            f"{out_dir} holds a {kind} study, not a {study} study (a folder holds one study "
            "kind); use another --out"
        )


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
    old = read_config(out_dir)
    if old is not None:
        study = config.get("study")
        if study is not None:
            check_study_kind(out_dir, str(study))
        if normalise is not None:
            old = normalise(old)
        fields = [k for k in key_fields if k != COUNT]
        norm = json.loads(json.dumps(dict(config), default=str))
        a, b = identity(old), identity(norm)
        diff = [_differs(k, a.get(k), b.get(k)) for k in fields if a.get(k) != b.get(k)]
        if diff:
            raise StudyError(
                f"{out_dir} holds a different study (differs in {'; '.join(diff)}); "
                "use another --out or remove the folder"
            )
        grown = _extended(read_config(out_dir) or {}, norm)
        if grown is not None:  # more trials than it held: config.json says how many now
            atomic_write_json(path, grown)
        return True
    atomic_write_json(path, dict(config))
    return False


def _extended(stored: dict[str, Any], new: Mapping[str, Any]) -> dict[str, Any] | None:
    """`stored` saying it holds `new`'s trial count, when that is larger; else None.

    The count is a config's ``trials`` entry, or (a config without one) its preset's; a
    preset stored before ``--trials`` was ``--set trials`` may hold another number.
    """

    def count(config: Mapping[str, Any]) -> Any:
        preset = config.get("preset")
        inner = preset.get(COUNT) if isinstance(preset, Mapping) else None
        return config.get(COUNT, inner)

    was, want = count(stored), count(new)
    if type(want) is not int or (type(was) is int and want <= was):
        return None
    grown = json.loads(json.dumps(stored))
    if COUNT in grown:
        grown[COUNT] = want
    if isinstance(grown.get("preset"), dict):
        grown["preset"][COUNT] = want
    return grown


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

    def __init__(
        self, path: Path, key_fields: tuple[str, ...], required: Iterable[str] = ()
    ) -> None:
        self.path = Path(path)
        self.key_fields = key_fields
        #: Fields every record must have (the keys too); a line without one is refused.
        self.required = tuple(dict.fromkeys([*key_fields, *required]))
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
            except JSON_ERRORS:
                raise StudyError(
                    f"{self.path}:{n} is corrupt; remove the line or the file"
                ) from None
            missing = (
                list(self.required)
                if not isinstance(rec, dict)
                else [k for k in self.required if k not in rec]
            )
            if missing:
                raise StudyError(
                    f"{self.path}:{n} is not a trial record of this study (no "
                    f"{', '.join(missing[:4])}); remove the line or the file"
                )
            try:
                self._records.setdefault(self._key(rec), rec)
            except TypeError:  # an unhashable key value (a list, an object)
                raise StudyError(
                    f"{self.path}:{n} has a malformed key; remove the line or the file"
                ) from None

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
