"""The options every study command shares, declared once: `study_command` and `StudyOptions`.

A study function declares only its own options and takes one `StudyOptions`; the decorator
adds the shared ones (`COMMON`) to its typer signature and `StudyOptions.preset` /
`StudyOptions.prepare` are the one effective-preset -> client limits -> executor -> VLM chain.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vlmsearch.cli.checks import check_out_dir, check_out_file, check_workers
from vlmsearch.cli.client import (
    BACKEND_HELP,
    BASE_URL_HELP,
    CAPABILITIES_OPTION,
    CONCURRENCY_OPTION,
    MODEL_HELP,
    RPM_OPTION,
    SAVE_TRACES_OPTION,
    TPM_OPTION,
    client_limits,
    study_backend,
)
from vlmsearch.cli.options import SET_OPTION, effective_preset, same_as, sets_field

if TYPE_CHECKING:  # pragma: no cover - imported on use to keep --help fast
    from vlmsearch.config import Preset
    from vlmsearch.study.backends import BackendSpec
    from vlmsearch.study.concurrency import ClientLimits

__all__ = ["COMMON", "Prepared", "StudyOptions", "study_command", "trials_option"]

_EXECUTOR_HELP = "local (process pool), serial, or ray."


def _option(default: Any, *decls: str, **kw: Any) -> Any:
    return typer.Option(default, *decls, **kw)


#: name -> (annotation, the default typer option) of every shared study option, in the
#: order `--help` lists them after the study's own options (`preset` and `sets` first).
COMMON: dict[str, tuple[Any, Any]] = {
    "preset": (str, _option("paper", "--preset", help="Preset name (paper, quick, ...).")),
    "sets": (list[str] | None, SET_OPTION),
    "backend": (str | None, _option(None, "--backend", help=BACKEND_HELP)),
    "model": (str | None, _option(None, "--model", help=MODEL_HELP)),
    "base_url": (str | None, _option(None, "--base-url", help=BASE_URL_HELP)),
    "capabilities": (str | None, CAPABILITIES_OPTION),
    "rpm": (float | None, RPM_OPTION),
    "tpm": (float | None, TPM_OPTION),
    "executor": (str, _option("local", "--executor", help=_EXECUTOR_HELP)),
    "workers": (
        int | None,
        _option(None, "--workers", min=1, help="Worker processes (default: all CPUs)."),
    ),
    "address": (
        str | None,
        _option(None, "--address", help="Ray cluster address (default: start local)."),
    ),
    "concurrency": (int, CONCURRENCY_OPTION),
    "save_traces": (bool, SAVE_TRACES_OPTION),
    "progress": (bool, _option(True, "--progress/--no-progress", help="Show a progress bar.")),
    "yes": (bool, _option(False, "--yes", "-y", help="Do not ask before paid requests.")),
}
_FIRST = ("preset", "sets")


def trials_option(help: str) -> Any:
    """A study's ``--trials`` (None: its default, which `help` names): an alias of
    ``--set trials`` (`StudyOptions.effective`)."""
    return typer.Option(None, "--trials", min=1, help=f"{help} {same_as('--trials')}")


@dataclass(frozen=True)
class Prepared:
    """What `StudyOptions.prepare` checked and built: the client limits and the study's VLM
    (None: the default embedded VLM, which the study builds itself)."""

    limits: ClientLimits
    backend: BackendSpec | None


@dataclass(frozen=True)
class StudyOptions:
    """The shared options one study command was given (`declared`: the ones it has; the
    others keep their defaults and are not passed on by `engine`)."""

    declared: frozenset[str]
    preset: str = "paper"
    sets: list[str] | None = None
    backend: str | None = None
    model: str | None = None
    base_url: str | None = None
    capabilities: str | None = None
    rpm: float | None = None
    tpm: float | None = None
    executor: str = "local"
    workers: int | None = None
    address: str | None = None
    concurrency: int = 1
    save_traces: bool = False
    progress: bool = True
    yes: bool = False

    def effective(
        self,
        *,
        world: bool = True,
        trials: int | None = None,
        default_trials: int | None = None,
        **flags: Any,
    ) -> Preset:
        """The effective preset: --preset, the VLM flags, --trials and `flags` (all `--set`
        aliases, `options.FLAG_KEYS`), then every --set; checked (one-line errors, exit 2).

        Its ``trials`` is the study's trial count: --trials (or ``--set trials``), else the
        study's own `default_trials` (None: the preset's).
        """
        vlm = {
            "backend": self.backend,
            "model": self.model,
            "base_url": self.base_url,
            "capabilities": self.capabilities,
        }
        p = effective_preset(self.preset, self.sets, world=world, trials=trials, **vlm, **flags)
        if default_trials is not None and trials is None and not sets_field(self.sets, "trials"):
            p = dataclasses.replace(p, trials=default_trials)
        return p

    def limits(self, preset: Preset) -> ClientLimits:
        """The client limits for `preset`'s backend, after checking every client option and
        the executor (a bad value: one line, exit 2, before any file)."""
        b = preset.backend
        limits = client_limits(b.kind, self.concurrency, self.rpm, self.tpm, b.capabilities)
        if "executor" in self.declared:
            from vlmsearch.study.executors import make_executor

            make_executor(
                self.executor, workers=self.workers, address=self.address,
                concurrency=self.concurrency,
            )  # fmt: skip
        check_workers(self.workers)
        return limits

    def prepare(
        self,
        preset: Preset,
        what: str,
        *,
        out: Path | None = None,
        out_file: bool = False,
        kind: str | None = None,
        with_vlm: bool = True,
    ) -> Prepared:
        """Check the client options and the executor, then `out` (a folder, or with
        `out_file` a file; with `kind` the study kind of a folder made before), then build
        the study's VLM; a remote one asks before `what` sends requests (--yes skips)."""
        limits = self.limits(preset)
        if out is not None:
            if out_file:
                check_out_file(out, "--out")
            else:
                check_out_dir(out)
        if kind is not None and out is not None:
            from vlmsearch.study.store import check_study_kind

            check_study_kind(out, kind)
        return Prepared(limits, study_backend(preset, self.yes, what, with_vlm=with_vlm))

    def engine(self, limits: ClientLimits) -> dict[str, Any]:
        """The engine's keyword arguments (executor, workers, address, concurrency,
        save_traces, progress) for the options this command declares."""
        values = {
            "executor": self.executor,
            "workers": self.workers,
            "address": self.address,
            "concurrency": limits.concurrency,
            "save_traces": self.save_traces,
            "progress": self.progress,
        }
        return {k: v for k, v in values.items() if k in self.declared}


def study_command(
    app: typer.Typer,
    name: str,
    *,
    without: Collection[str] = (),
    defaults: Mapping[str, Any] | None = None,
    helps: Mapping[str, str] | None = None,
) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Register a study function on `app` as command `name`, with the `COMMON` options
    (less `without`; `defaults` and `helps` replace an option's default or help text).

    The function declares its own options and one parameter ``opts: StudyOptions``, which
    receives the shared ones. Without ``address`` the executor help leaves out Ray.
    """
    unknown = (set(without) | set(defaults or {}) | set(helps or {})) - set(COMMON)
    if unknown:
        raise KeyError(f"not common study options: {sorted(unknown)}")
    declared = frozenset(n for n in COMMON if n not in without)
    helps = dict(helps or {})
    if "address" not in declared:
        helps.setdefault("executor", "local (process pool) or serial.")

    def option(n: str) -> inspect.Parameter:
        annotation, opt = COMMON[n]
        changes: dict[str, Any] = {}
        if n in (defaults or {}):
            changes["default"] = (defaults or {})[n]
        if n in helps:
            changes["help"] = helps[n]
        opt = _copy_option(opt, changes)
        return inspect.Parameter(
            n, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=annotation
        )

    def decorate(func: Callable[..., None]) -> Callable[..., None]:
        own = [p for p in inspect.signature(func, eval_str=True).parameters.values()]
        if not own or own[-1].name != "opts":
            raise TypeError(f"{func.__name__} must end with the parameter opts: StudyOptions")
        own_params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own[:-1]]
        first = [option(n) for n in _FIRST if n in declared]
        rest = [option(n) for n in COMMON if n in declared and n not in _FIRST]

        @functools.wraps(func)
        def command(**kwargs: Any) -> None:
            shared = {n: kwargs.pop(n) for n in declared}
            func(**kwargs, opts=StudyOptions(declared=declared, **shared))

        params = first + own_params + rest
        command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in params} | {"return": None}
        # typer reads `__signature__` (inspect stops unwrapping there), not `func`'s
        app.command(name)(command)
        return command

    return decorate


def _copy_option(opt: Any, changes: dict[str, Any]) -> Any:
    """A copy of the typer option `opt` with `changes` (default, help): options are
    mutable objects, and each command gets its own."""
    import copy

    new = copy.copy(opt)
    for key, value in changes.items():
        setattr(new, key, value)
    return new
