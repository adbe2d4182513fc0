"""docs/cli.md is generated from the app: every command is on it, no hidden alias is."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from vlmsearch.cli import COMMANDS, Group

mkdocs_click = pytest.importorskip("mkdocs_click")  # the dev extra
markdown = pytest.importorskip("markdown")

PAGE = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _html() -> str:
    md = markdown.Markdown(extensions=[mkdocs_click.makeExtension(), "attr_list"])
    return str(md.convert(PAGE.read_text(encoding="utf-8")))


def test_the_reference_lists_every_command_and_no_alias() -> None:
    from vlmsearch.cli.lazy import aliases_of

    html = _html()
    headings = re.findall(r"<h\d[^>]*>(.*?)</h\d>", html)
    titles = {re.sub(r"<[^>]+>", "", h).strip() for h in headings}
    want = set(COMMANDS) | {
        s for e in COMMANDS.values() if isinstance(e, Group) for s in e.commands
    }
    assert want <= titles
    hidden = set(aliases_of(COMMANDS)) - want  # `sweep`, `calibrate`, ... keep their names
    assert not hidden & titles
    for old in hidden:
        assert f"vlmsearch {old}" not in html, old
    assert "--seeds" not in html and "--condition " not in html  # hidden old options
    assert "vlmsearch study search [OPTIONS]" in html  # usage lines of the real commands
