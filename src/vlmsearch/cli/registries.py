"""`vlmsearch list planners|backends|interfaces|executors`: what is registered, plugins too."""

from __future__ import annotations

import importlib

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.lazy import command_app

__all__ = ["list_registered"]

commands = command_app()


#: kind -> (module, registry attribute); imported on use so `--help` stays fast.
REGISTRIES = {
    "planners": ("vlmsearch.planning", "PLANNERS"),
    "backends": ("vlmsearch.vlm.query", "BACKENDS"),
    "interfaces": ("vlmsearch.vlm.interfaces", "INTERFACES"),
    "executors": ("vlmsearch.study.executors", "EXECUTORS"),
    "stopping-rules": ("vlmsearch.planning.stopping", "STOPPING_RULES"),
    "query-policies": ("vlmsearch.planning.query_policy", "QUERY_POLICIES"),
}


@commands.command("list")
def list_registered(
    kind: str = typer.Argument(
        "planners",
        help="planners, backends, interfaces, executors, stopping-rules or query-policies.",
    ),
) -> None:
    """List registered planners, backends, interfaces or executors (entry-point plugins too).

    Each line: the name (as used in specs, e.g. `--conditions NAME:key=value`), its
    parameters with defaults, and where it comes from (vlmsearch or the plugin's package).
    """
    k = kind.strip().lower()
    if k not in REGISTRIES:
        fail(f"unknown kind {kind!r}; use one of: {', '.join(REGISTRIES)}")
    module, attr = REGISTRIES[k]
    reg = getattr(importlib.import_module(module), attr)
    rows = reg.describe()
    width = max((len(n) for n, _, _ in rows), default=4)
    for name, params, origin in rows:
        typer.echo(f"{name:<{width}}  {params or '-'}  [{origin}]")
