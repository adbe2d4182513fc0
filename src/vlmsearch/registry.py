"""One small registry type for everything chosen by name, and `name:key=value` specs.

Planners, VLM backends, elicitation interfaces, executors (and later stopping rules and
query policies) are each a `Registry`: a read-only mapping from name to factory, filled by
``@REGISTRY.register("name")`` in our code and by Python entry points (group e.g.
``vlmsearch.planners``) in third-party packages, so a plugin adds a planner without editing
ours. A component is named on the command line by a *spec*, ``name`` or
``name:key=value:key=value`` (`parse_spec`), and built with `Registry.make`, which checks
the keys against the factory's signature and converts each value by its annotation.
"""

from __future__ import annotations

import contextlib
import inspect
import math
import threading
import typing
import warnings
from collections.abc import Callable, Iterator, Mapping
from importlib import metadata
from typing import Any, Generic, TypeVar

from vlmsearch.errors import ConfigError

__all__ = ["Registry", "Spec", "format_spec", "parse_spec", "parse_value"]

T = TypeVar("T")
F = TypeVar("F")


class Spec(typing.NamedTuple):
    """A parsed component spec: the registered name and its keyword parameters."""

    name: str
    params: dict[str, Any]


def parse_value(text: str) -> Any:
    """A spec value as Python: bool (true/false), int, float (finite), else the string."""
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(s)
    except ValueError:
        pass
    try:
        x = float(s)
    except ValueError:
        return s
    if not math.isfinite(x):
        raise ConfigError(f"value {text!r} is not a finite number")
    return x


def parse_spec(spec: str, *, positional: tuple[str, ...] = ()) -> Spec:
    """Parse ``name`` or ``name:key=value:...``; bare values fill `positional` names in order.

    ``eig:alpha=0.5:beta=0.5`` → ``Spec("eig", {"alpha": 0.5, "beta": 0.5})``; with
    ``positional=("alpha", "beta")`` the legacy ``eig:0.5:0.5`` parses the same. A repeated
    key, an empty key, or more bare values than `positional` names raise `ConfigError`.
    """
    parts = [p.strip() for p in str(spec).strip().split(":")]
    name = parts[0].lower()
    if not name:
        raise ConfigError(f"empty name in spec {spec!r}")
    params: dict[str, Any] = {}
    n_bare = 0
    for part in parts[1:]:
        if "=" in part:
            key, _, value = part.partition("=")
            key = key.strip()
            if not key.isidentifier():
                raise ConfigError(f"bad key {key!r} in spec {spec!r}")
        else:
            if n_bare >= len(positional):
                raise ConfigError(
                    f"bad spec {spec!r}: write parameters as key=value (e.g. {name}:key=1)"
                )
            key, value = positional[n_bare], part
            n_bare += 1
        if key in params:
            raise ConfigError(f"repeated key {key!r} in spec {spec!r}")
        params[key] = parse_value(value)
    return Spec(name, params)


def format_spec(name: str, params: Mapping[str, Any]) -> str:
    """The canonical spec text of (name, params): keys in the given order, ``%g`` numbers."""

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return f"{v:g}"
        return str(v)

    return ":".join([name, *(f"{k}={fmt(v)}" for k, v in params.items())])


def _convert(value: Any, annotation: Any, key: str, where: str) -> Any:
    """Convert a parsed spec value to a parameter's annotated type (int, float, bool, str)."""
    ann = annotation
    if isinstance(ann, str):
        ann = {"int": int, "float": float, "bool": bool, "str": str}.get(ann.split("|")[0].strip())
    if ann is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if ann is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{where}: {key} must be an integer, got {value!r}")
    if ann is bool and not isinstance(value, bool):
        raise ConfigError(f"{where}: {key} must be true or false, got {value!r}")
    if ann is float and not isinstance(value, float):
        raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
    if ann is str and not isinstance(value, str):
        return str(value)
    return value


def signature_params(factory: Callable[..., Any]) -> dict[str, inspect.Parameter]:
    """Keyword parameters a factory accepts (``self``, ``*args``, ``**kw`` left out)."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return {}
    return {
        n: p
        for n, p in sig.parameters.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


class Registry(Mapping[str, T], Generic[T]):
    """Name → factory, filled by `register` and by the entry-point group `group`.

    Read as a mapping (``REG[name]``, ``name in REG``, ``list(REG)``); entry points load
    lazily on the first read. A plugin whose import fails is skipped with a warning naming
    it, so one broken package does not take the others down.
    """

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind
        self.group = group
        self._items: dict[str, T] = {}
        self._origin: dict[str, str] = {}
        self._loaded = group is None
        self._lock = threading.RLock()

    # -- filling -------------------------------------------------------------------------------

    def register(
        self, name: str, obj: T | None = None, *, replace: bool = False, origin: str = "vlmsearch"
    ) -> Any:
        """Register `obj` under `name`; without `obj`, return a decorator that does."""

        def add(o: F) -> F:
            key = name.lower()
            with self._lock:
                if key in self._items and not replace and self._items[key] is not o:
                    raise ConfigError(f"{self.kind} {key!r} is already registered")
                self._items[key] = o  # type: ignore[assignment]
                self._origin[key] = origin
            return o

        if obj is not None:
            return add(obj)
        return add

    def unregister(self, name: str) -> None:
        with self._lock:
            self._items.pop(name.lower(), None)
            self._origin.pop(name.lower(), None)

    def load_entry_points(self) -> None:
        """Read the entry-point group once (idempotent); our own names win over plugins."""
        with self._lock:
            if self._loaded:
                return
            self._loaded = True
            for ep in metadata.entry_points(group=self.group or ""):
                key = ep.name.lower()
                if key in self._items:
                    continue
                try:
                    obj = ep.load()
                except Exception as exc:  # a plugin's own bug must not break ours
                    warnings.warn(
                        f"skipping {self.kind} plugin {ep.name!r} ({ep.value}): "
                        f"{type(exc).__name__}: {exc}",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                    continue
                dist = getattr(ep, "dist", None)
                self._items[key] = obj
                self._origin[key] = f"plugin {dist.name}" if dist is not None else "plugin"

    # -- reading -------------------------------------------------------------------------------

    def __getitem__(self, name: str) -> T:
        self.load_entry_points()
        try:
            return self._items[str(name).lower()]
        except KeyError:
            raise ConfigError(
                f"unknown {self.kind} {name!r}; known: {', '.join(self.names()) or 'none'}"
            ) from None

    def __iter__(self) -> Iterator[str]:
        self.load_entry_points()
        return iter(sorted(self._items))

    def __len__(self) -> int:
        self.load_entry_points()
        return len(self._items)

    def __contains__(self, name: object) -> bool:
        self.load_entry_points()
        return isinstance(name, str) and name.lower() in self._items

    def names(self) -> tuple[str, ...]:
        self.load_entry_points()
        return tuple(sorted(self._items))

    def origin(self, name: str) -> str:
        """Where `name` came from: ``vlmsearch`` or ``plugin <distribution>``."""
        self[name]
        return self._origin.get(name.lower(), "vlmsearch")

    def parameters(self, name: str) -> dict[str, inspect.Parameter]:
        """The keyword parameters of the factory registered as `name`."""
        return signature_params(self[name])  # type: ignore[arg-type]

    def check_params(self, name: str, params: Mapping[str, Any]) -> dict[str, Any]:
        """Params checked against the factory's signature and converted by annotation."""
        allowed = self.parameters(name)
        where = f"{self.kind} {name!r}"
        unknown = [k for k in params if k not in allowed]
        if unknown:
            known = ", ".join(allowed) or "none"
            raise ConfigError(
                f"{where} has no parameter {', '.join(map(repr, unknown))}; known: {known}"
            )
        try:
            hints = typing.get_type_hints(self[name])
        except Exception:
            hints = {}
        if inspect.isclass(self[name]):
            with contextlib.suppress(Exception):  # unresolvable annotations: keep as parsed
                hints = {**typing.get_type_hints(self[name].__init__), **hints}  # type: ignore[misc]
        out: dict[str, Any] = {}
        for k, v in params.items():
            ann = hints.get(k, allowed[k].annotation)
            if ann is inspect.Parameter.empty:
                out[k] = v
                continue
            # X | None → X
            args = typing.get_args(ann)
            if args and type(None) in args:
                rest = [a for a in args if a is not type(None)]
                ann = rest[0] if len(rest) == 1 else Any
            out[k] = _convert(v, ann, k, where)
        return out

    def make(self, name: str, **params: Any) -> Any:
        """Build `name` with `params` (checked by `check_params`)."""
        factory = self[name]
        return factory(**self.check_params(name, params))  # type: ignore[operator]

    def make_spec(self, spec: str | Spec, *, positional: tuple[str, ...] = ()) -> Any:
        s = spec if isinstance(spec, Spec) else parse_spec(spec, positional=positional)
        return self.make(s.name, **s.params)

    def describe(self) -> list[tuple[str, str, str]]:
        """(name, parameters with defaults, origin) for every entry, for listings."""
        rows = []
        for name in self.names():
            parts = []
            for p in self.parameters(name).values():
                parts.append(p.name if p.default is p.empty else f"{p.name}={p.default!r}")
            rows.append((name, ", ".join(parts), self.origin(name)))
        return rows

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, group={self.group!r}, names={list(self._items)})"
