"""The click object of the whole CLI, for the generated reference page (docs/cli.md).

`mkdocs-click` documents a click command found as a module attribute; the typer app is
not one, so this module builds it once (`typer.main.get_command`). Hidden aliases are left
out of the page, as they are out of `--help`.
"""

from __future__ import annotations

import typer

from vlmsearch.cli import app

__all__ = ["cli"]

cli = typer.main.get_command(app)
