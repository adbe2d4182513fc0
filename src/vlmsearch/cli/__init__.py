"""Command-line front: parse, call the library, print. Thin by design.

The commands are grouped (`vlmsearch study search`, `vlmsearch vlm ask`, `vlmsearch world
render`, ...) and listed in one table, `COMMANDS`, which also gives their order and the
short help of `--help`; each command's module is imported only when that command runs
(`cli.lazy`), so `vlmsearch --help` loads neither numpy nor pandas. The flat names of
before (`search-study`, `ask`, ...) stay hidden aliases of the same commands. A new
command is a function on its module's `commands` and one row here. User mistakes (a
click usage error or any `VlmsearchError`) print one line on stderr and exit with code 2;
no traceback reaches the user.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import NoReturn

import typer

try:  # typer >= 0.26 vendors click; older releases depend on it
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - depends on the installed typer
    from click import exceptions as _cx  # type: ignore[no-redef]

from vlmsearch import __version__
from vlmsearch.cli.lazy import Command, Entry, Group, LazyGroup, aliases_of
from vlmsearch.errors import VlmsearchError

__all__ = ["COMMANDS", "Command", "Group", "app", "confirm", "fail", "main"]

#: Every command: name -> `Command(module under vlmsearch.cli, short help, old flat name)` or
#: a `Group` of them. The order is the order of `--help`: the main job first, then the
#: studies, one episode and its replay, the VLM, the world, the floor plans, the registries.
COMMANDS: dict[str, Entry] = {
    "reproduce": Command("reproduce", "The paper's three stages in one run; writes report.md."),
    "study": Group(
        "Run or resume a study: paired trials, a summary, figures.",
        {
            "search": Command(
                "search", "The search-and-identify study (paper Fig. 3).", "search-study"
            ),
            "interface": Command(
                "studies",
                "Compare the six elicitation interfaces (paper Fig. 2).",
                "interface-study",
            ),
            "sweep": Command("sweep", "A grid of preset overrides x planner conditions.", "sweep"),
            "team": Command("team", "K robots x sharing x planning on paired seeds.", "team-study"),
            "count": Command(
                "count", "True candidate count x what the agent is told of it.", "count-study"
            ),
            "query": Command(
                "query",
                "Query policies (every, selective, budget) x EIG weightings.",
                "query-study",
            ),
            "stop": Command(
                "stop",
                "threshold:eta against certified risk:EPS on held-out seeds.",
                "stop-study",
            ),
            "baselines": Command(
                "baselines",
                "The field's baselines beside EIG (docs/baselines.md).",
                "baseline-study",
            ),
            "fit": Command(
                "fit",
                "Fit the paper preset's free parameters to its baselines.",
                "fit-preset",
            ),
            "calibrate": Command(
                "studies", "Fit reliability weights w(attribute, image quality).", "calibrate"
            ),
            "calibrate-stop": Command(
                "stop", "Certify a stopping threshold on calibration episodes.", "calibrate-stop"
            ),
        },
    ),
    "episode": Command("episode", "Run one seeded episode and report it (trace, replay, GIF)."),
    "replay": Command("replay", "Replay a saved episode trace: an HTML page or an animation."),
    "vlm": Group(
        "Ask, serve or parse with a vision-language model.",
        {
            "ask": Command(
                "vlm", "Ask a VLM about one image: a distribution per attribute.", "ask"
            ),
            "serve": Command(
                "serve", "Serve the embedded VLM as an OpenAI-compatible server.", "serve"
            ),
            "parse": Command(
                "describe", "Parse a free-form description into value weights.", "parse"
            ),
        },
    ),
    "world": Group(
        "The simulated world: scenarios, renders, a demo contact sheet.",
        {
            "scenario": Command(
                "world", "Generate one seeded environment and print it.", "scenario"
            ),
            "render": Command("world", "Render a described object to a PNG.", "render"),
            "demo": Command(
                "world", "Render every candidate of a scenario to a contact sheet.", "demo"
            ),
        },
    ),
    "map": Group(
        "Floor plans: list the built-in maps, draw one and summarize it.",
        {
            "list": Command("maps", "List the built-in floor plans (builtin:NAME)."),
            "show": Command("maps", "Draw a floor plan to a PNG and print a summary line."),
        },
    ),
    "list": Command("registries", "List registered planners, backends, interfaces and plugins."),
}


class _Root(LazyGroup):
    table = COMMANDS
    aliases = aliases_of(COMMANDS)


app = typer.Typer(
    name="vlmsearch",
    cls=_Root,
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
    format_warning = warnings.formatwarning
    # a library warning (pyarrow missing, a cache moved aside) is one line, like errors
    warnings.formatwarning = lambda msg, *_a, **_k: f"vlmsearch: warning: {_one_line(str(msg))}\n"
    try:
        return _run(argv)
    finally:
        warnings.formatwarning = format_warning


def _run(argv: list[str] | None) -> int:
    try:
        if os.environ.get("VLMSEARCH_FIGURES"):  # a bad value fails before any work
            from vlmsearch.study.figures import figure_formats

            figure_formats()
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
