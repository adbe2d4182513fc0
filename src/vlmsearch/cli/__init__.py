"""Command-line front: parse, call the library, print. Thin by design.

Every module in this package registers its commands on `app` when imported
(`main` imports them all), so a new area adds one file here and nothing else.
User mistakes (a click usage error or any `VlmsearchError`) print one line on
stderr and exit with code 2; no traceback reaches the user.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import warnings
from typing import NoReturn

import typer

try:  # typer >= 0.26 vendors click; older releases depend on it
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - depends on the installed typer
    from click import exceptions as _cx  # type: ignore[no-redef]

from vlmsearch import __version__
from vlmsearch.errors import VlmsearchError

__all__ = ["app", "main"]

app = typer.Typer(
    name="vlmsearch",
    help="Robot target search with vision-language models under spatial-semantic uncertainty.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"vlmsearch {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Show the version."
    ),
) -> None:
    """Robot target search with VLMs under spatial-semantic uncertainty."""


#: Order of `vlmsearch --help`: the main job first, then studies, tools, the world.
HELP_ORDER = (
    "reproduce",
    "search-study",
    "sweep",
    "interface-study",
    "calibrate",
    "episode",
    "replay",
    "ask",
    "serve",
    "scenario",
    "parse",
    "render",
    "demo",
    "list",
)


def _command_name(cmd: typer.models.CommandInfo) -> str:
    name = cmd.name or (cmd.callback.__name__ if cmd.callback else "")
    return name.replace("_", "-")


def _load_commands() -> None:
    for mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if not mod.name.startswith("_"):
            importlib.import_module(f"{__name__}.{mod.name}")
    rank = {n: i for i, n in enumerate(HELP_ORDER)}
    app.registered_commands.sort(key=lambda c: rank.get(_command_name(c), len(rank)))


def fail(message: str) -> NoReturn:
    """Raise the one-line user error the CLI reports with exit code 2."""
    raise _cx.UsageError(message)


def confirm(question: str, yes: bool) -> None:
    """Ask `question` unless `yes`; anything but y/yes aborts (exit 130).

    On a terminal this is the usual prompt. Without one, an answer piped on stdin counts;
    with none there is nobody to ask, and that is a usage error (exit 2) telling the user
    to pass --yes.
    """
    if yes:
        return
    try:
        interactive = sys.stdin is not None and sys.stdin.isatty()
    except (AttributeError, ValueError, OSError):
        interactive = False
    if interactive:
        if not typer.confirm(question, default=False, err=True):
            raise typer.Abort()
        return
    try:
        line = sys.stdin.readline() if sys.stdin is not None else ""
    except (OSError, ValueError):
        line = ""
    if not line:
        fail(f"{question.rstrip('?')}: there is no terminal to ask; pass --yes to go ahead")
    answer = line.strip().lower()
    typer.echo(f"{question} [y/N]: {answer}", err=True)
    if answer not in ("y", "yes"):
        raise typer.Abort()


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns the process exit code."""
    _load_commands()
    format_warning = warnings.formatwarning
    # a library warning (pyarrow missing, a cache moved aside) is one line, like errors
    warnings.formatwarning = lambda msg, *_a, **_k: f"vlmsearch: warning: {_one_line(str(msg))}\n"
    try:
        return _run(argv)
    finally:
        warnings.formatwarning = format_warning


def _run(argv: list[str] | None) -> int:
    try:
        rv = app(args=argv, prog_name="vlmsearch", standalone_mode=False)
    except _cx.NoArgsIsHelpError as exc:
        print(exc.format_message())
        return 0
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        print("vlmsearch: aborted", file=sys.stderr)
        return 130
    except _cx.ClickException as exc:
        print(f"vlmsearch: error: {_one_line(exc.format_message())}", file=sys.stderr)
        return 2
    except VlmsearchError as exc:
        print(f"vlmsearch: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:
        # The checks before any work name the flag; this is the net for what happens later
        # (a disk filling up, a folder removed under a running study).
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"vlmsearch: error: {where}{_one_line(exc.strerror or str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vlmsearch: interrupted", file=sys.stderr)
        return 130
    return int(rv) if isinstance(rv, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
