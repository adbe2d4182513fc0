"""The grouped CLI (issue 26): one table of commands, hidden old names, a lazy `--help`."""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import vlmsearch.cli
from vlmsearch.cli import COMMANDS, Group, app, main

#: Every old flat name and the command it now is (COMMON.md of issue 26).
OLD_NAMES = {
    "search-study": "study search",
    "interface-study": "study interface",
    "sweep": "study sweep",
    "team-study": "study team",
    "count-study": "study count",
    "query-study": "study query",
    "stop-study": "study stop",
    "baseline-study": "study baselines",
    "fit-preset": "study fit",
    "calibrate": "study calibrate",
    "calibrate-stop": "study calibrate-stop",
    "ask": "vlm ask",
    "serve": "vlm serve",
    "parse": "vlm parse",
    "scenario": "world scenario",
    "render": "world render",
    "demo": "world demo",
}


def _root():  # type: ignore[no-untyped-def]
    import typer

    return typer.main.get_command(app)


def _resolve(path: str):  # type: ignore[no-untyped-def]
    cmd = _root()
    for name in path.split():
        cmd = cmd.get_command(None, name)
        assert cmd is not None, path
    return cmd


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    capsys.readouterr()
    assert main([*argv, "--help"]) == 0
    return capsys.readouterr().out


def test_the_groups_are_the_agreed_ones() -> None:
    assert list(COMMANDS) == [
        "reproduce", "study", "episode", "replay", "vlm", "world", "map", "list"
    ]  # fmt: skip
    groups = {n: list(e.commands) for n, e in COMMANDS.items() if isinstance(e, Group)}
    assert groups == {
        "study": ["search", "interface", "sweep", "team", "count", "query", "stop",
                  "baselines", "fit", "calibrate", "calibrate-stop"],
        "vlm": ["ask", "serve", "parse"],
        "world": ["scenario", "render", "demo"],
        "map": ["list", "show"],
    }  # fmt: skip


def test_help_lists_the_table_in_its_order(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(capsys)
    listed = [line.split()[0] for line in text.split("Commands:")[1].splitlines() if line.strip()]
    assert listed == list(COMMANDS)
    study = _help(capsys, "study")
    listed = [line.split()[0] for line in study.split("Commands:")[1].splitlines() if line.strip()]
    assert listed == list(COMMANDS["study"].commands)  # type: ignore[union-attr]
    assert not hasattr(vlmsearch.cli, "HELP_ORDER")


@pytest.mark.parametrize(("old", "new"), sorted(OLD_NAMES.items()))
def test_every_old_name_is_hidden_and_runs_the_same_command(
    old: str, new: str, capsys: pytest.CaptureFixture[str]
) -> None:
    group = new.split()[0]
    for shown in (_help(capsys), _help(capsys, group)):
        names = {line.split()[0] for line in shown.split("Commands:")[1].splitlines() if line}
        assert old not in names or old == new.split()[1]  # `study sweep` keeps its own name
    alias, cmd = _resolve(old), _resolve(new)
    assert alias is cmd and alias.callback is cmd.callback
    # the same options, and the same page but for the name it was called by
    old_page, new_page = _help(capsys, old), _help(capsys, *new.split())
    assert old_page.replace(f"vlmsearch {old}", f"vlmsearch {new}") == new_page


def test_an_old_name_behaves_the_same(capsys: pytest.CaptureFixture[str]) -> None:
    outs = []
    for argv in (["scenario"], ["world", "scenario"]):
        capsys.readouterr()
        assert main([*argv, "--preset", "quick", "--seed", "3", "--json"]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0] == outs[1]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["nope"], "No such command 'nope'"),
        (["studdy", "search"], "Did you mean 'study'"),
        (["study", "serch"], "Did you mean 'search'"),
        (["study", "search-study"], "No such command 'search-study'"),  # aliases: root only
        (["vlm", "render"], "No such command 'render'"),
        (["world", "scenario", "--nope"], "No such option"),
    ],
)
def test_unknown_group_or_command_is_one_line_exit_2(
    argv: list[str], words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vlmsearch: error: ") and words in lines[0]
    assert cap.out == ""


def test_a_group_alone_prints_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    for group in ("study", "vlm", "world", "map"):
        capsys.readouterr()
        assert main([group]) == 0
        assert f"Usage: vlmsearch {group} [OPTIONS] COMMAND" in capsys.readouterr().out


def test_every_command_of_every_module_is_in_the_table() -> None:
    """A command defined on a module's `commands` but missing from the table is unreachable."""
    import typer

    listed = {
        (e.module, n)
        for name, entry in COMMANDS.items()
        for n, e in (entry.commands.items() if isinstance(entry, Group) else [(name, entry)])
    }
    defined = set()
    for mod in pkgutil.iter_modules(vlmsearch.cli.__path__):
        if mod.name.startswith("_"):  # __main__ runs the CLI
            continue
        m = importlib.import_module(f"vlmsearch.cli.{mod.name}")
        if isinstance(getattr(m, "commands", None), typer.Typer):
            defined |= {(mod.name, c.name) for c in m.commands.registered_commands}
    assert defined == listed


def test_help_imports_no_command_module() -> None:
    """`vlmsearch --help` (and a group's) imports neither numpy nor pandas nor a command."""
    code = (
        "import sys\n"
        "from vlmsearch.cli import main\n"
        "assert main(sys.argv[1:]) == 0\n"
        "heavy = ('numpy', 'pandas', 'matplotlib', 'scipy', 'PIL', 'vlmsearch.study',\n"
        "         'vlmsearch.vlm', 'vlmsearch.config', 'vlmsearch.world')\n"
        "bad = sorted(m for m in sys.modules if m.startswith(heavy)\n"
        "             or m.startswith('vlmsearch.cli.') and m != 'vlmsearch.cli.lazy')\n"
        "print('LOADED', bad)\n"
    )
    src = str(Path(vlmsearch.cli.__file__).resolve().parents[2])
    for argv in (["--help"], ["study", "--help"], ["vlm"], []):
        done = subprocess.run(
            [sys.executable, "-c", code, *argv],
            capture_output=True,
            text=True,
            timeout=60,
            env={"PYTHONPATH": src, "PATH": ""},
        )
        assert done.returncode == 0, done.stderr
        assert "LOADED []" in done.stdout, (argv, done.stdout[-300:])


def test_a_command_loads_only_its_module() -> None:
    code = (
        "import sys\n"
        "from vlmsearch.cli import main\n"
        "assert main(['list', 'executors']) == 0\n"
        "print('LOADED', sorted(m for m in sys.modules if m.startswith('vlmsearch.cli.')))\n"
    )
    src = str(Path(vlmsearch.cli.__file__).resolve().parents[2])
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
        env={"PYTHONPATH": src, "PATH": ""},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "LOADED ['vlmsearch.cli.lazy', 'vlmsearch.cli.registries']" in done.stdout
