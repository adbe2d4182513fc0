"""Command groups that import a command's module only when that command runs.

Typer has no lazy loading of its own: it builds every click command from its function at
start-up, so each command module (and numpy, pandas, the study modules they import) would
load for `vlmsearch --help`. Click documents the way out ("Lazily Loading Subcommands"): a
group whose `list_commands`/`get_command` consult a table and import a module on demand.
`LazyGroup` is that pattern on typer's own group class, so parsing, `--help` layout and
errors stay typer's; the listing's short help comes from the table, so `--help` imports
nothing. Each command module keeps a private `typer.Typer` (`commands`) its functions
register on, which typer turns into the click command when the command is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from difflib import get_close_matches
from typing import Any

import typer
from typer.core import TyperGroup

try:  # typer >= 0.26 vendors click; older releases depend on it
    from typer import _click as click
except ImportError:  # pragma: no cover - depends on the installed typer
    import click  # type: ignore[no-redef]

__all__ = [
    "LazyGroup",
    "aliases_of",
    "command_app",
    "load",
]


@dataclass(frozen=True)
class Command:
    """A command in the table: the module under `vlmsearch.cli` that defines it, the short
    help `--help` lists, and the old flat name kept as a hidden alias (if any)."""

    module: str
    help: str
    alias: str | None = None


@dataclass(frozen=True)
class Group:
    """A group of commands (`vlmsearch study ...`): its help and its commands in order."""

    help: str
    commands: Mapping[str, Command] = field(default_factory=dict)


Entry = Command | Group


def command_app() -> typer.Typer:
    """The private Typer a command module registers its commands on (plain help text, as
    the root's, so every page looks alike)."""
    return typer.Typer(add_completion=False, rich_markup_mode=None, pretty_exceptions_enable=False)


_LOADED: dict[tuple[str, str], click.Command] = {}


def load(module: str, name: str, short_help: str) -> click.Command:
    """The click command `name` of `vlmsearch.cli.<module>` (built once, then the same object,
    so an alias and its new name run the very same command)."""
    key = (module, name)
    if key not in _LOADED:
        mod = importlib.import_module(f"vlmsearch.cli.{module}")
        cmd = typer.main.get_command(mod.commands)
        if isinstance(cmd, TyperGroup):  # a module with several commands
            cmd = cmd.commands[name]
        if cmd.name != name:
            raise LookupError(f"vlmsearch.cli.{module} defines {cmd.name!r}, not {name!r}")
        cmd.short_help = short_help  # the table's line, so the listing and the page agree
        _LOADED[key] = cmd
    return _LOADED[key]


class LazyGroup(TyperGroup):
    """A typer group whose commands come from a table (name -> `Command` | `Group`).

    Aliases are resolved by `get_command` but left out of `list_commands`, so they are
    hidden from `--help`, from shell completion and from the generated reference page.
    """

    table: Mapping[str, Entry] = {}
    #: hidden name -> "GROUP COMMAND" (or "COMMAND"): the root's old flat names
    aliases: Mapping[str, str] = {}

    def __init__(self, *, table: Mapping[str, Entry] | None = None, **attrs: Any) -> None:
        super().__init__(**attrs)
        if table is not None:
            self.table = table

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.table)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        path = self.aliases.get(cmd_name, cmd_name).split()
        entry = self.table.get(path[0])
        if entry is None:
            return None
        if isinstance(entry, Command):
            return load(entry.module, path[0], entry.help)
        group = _group(path[0], entry)
        return group if len(path) == 1 else group.get_command(ctx, path[1])

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The listing from the table alone: no command module is imported for `--help`."""
        rows = [(name, entry.help) for name, entry in self.table.items()]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        try:
            return super().resolve_command(ctx, args)
        except click.exceptions.UsageError as exc:
            # typer suggests from `self.commands`, which a lazy group leaves empty
            # (the names of --help first; else an old flat name, suggested as its new path)
            matches = get_close_matches(args[0], self.table) if args else []
            matches = matches or (get_close_matches(args[0], self.aliases) if args else [])
            if matches and "Did you mean" not in exc.message:
                paths = dict.fromkeys(self.aliases.get(m, m) for m in matches)
                shown = ", ".join(repr(m) for m in paths)
                exc.message = f"{exc.message.rstrip('.')}. Did you mean {shown}?"
            raise


def aliases_of(table: Mapping[str, Entry]) -> dict[str, str]:
    """Every old name in `table` -> the path of the command it names ("study search")."""
    out: dict[str, str] = {}
    for name, entry in table.items():
        subs = entry.commands.items() if isinstance(entry, Group) else [(None, entry)]
        for sub, cmd in subs:
            if cmd.alias is not None:
                out[cmd.alias] = name if sub is None else f"{name} {sub}"
    return out


_GROUPS: dict[str, LazyGroup] = {}


def _group(name: str, entry: Group) -> LazyGroup:
    if name not in _GROUPS:
        _GROUPS[name] = LazyGroup(
            name=name,
            table=entry.commands,
            help=entry.help,
            no_args_is_help=True,
            rich_markup_mode=None,
        )
    return _GROUPS[name]
