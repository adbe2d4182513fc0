"""The layers point one way: a module never imports a higher layer, not even in a function.

Order (DESIGN.md §2): config/errors/registry/util < world, world3d < vlm < belief < planning
< agent < env/episode/records < replay < study < cli. Every ``import`` and ``from ... import`` in
every module of src/vlmsearch is read with `ast` (module level, inside functions, under
TYPE_CHECKING alike) and relative imports are resolved.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vlmsearch"

LAYERS: dict[str, int] = {
    # the package's front door (`import vlmsearch`): it names the public API of every layer,
    # loaded on first use; no module imports a name from it but `__version__`
    "__init__": 10,
    "__main__": 9,
    "config": 0,
    "config3d": 0,  # the 3D world's preset section, re-exported by config
    "errors": 0,
    "numerics": 0,
    "registry": 0,
    "util": 0,
    "world": 1,
    "world3d": 1,  # the 3D world beside the 2D one: reads world (plans, line of sight)
    "vlm": 2,
    "belief": 3,
    "planning": 4,
    "agent": 5,
    "env": 6,
    "team": 6,
    "episode": 6,
    "records": 6,
    "replay": 7,
    "study": 8,
    "cli": 9,
}


def _modules() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _top(path: Path) -> str:
    return path.relative_to(SRC).parts[0].removesuffix(".py")


def _imported(path: Path) -> list[tuple[int, str]]:
    rel = path.relative_to(SRC).with_suffix("")
    package = ["vlmsearch", *rel.parts[:-1]]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join([*base, *([node.module] if node.module else [])])
                if node.module is None:  # from . import x
                    out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
                    continue
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
    return [(n, m) for n, m in out if m == "vlmsearch" or m.startswith("vlmsearch.")]


def test_every_module_has_a_layer() -> None:
    unknown = sorted({_top(p) for p in _modules()} - set(LAYERS))
    assert not unknown, f"add these top-level modules to LAYERS: {unknown}"


def test_no_upward_import() -> None:
    bad = []
    for path in _modules():
        own = LAYERS[_top(path)]
        for line, mod in _imported(path):
            parts = mod.split(".")
            if len(parts) < 2:
                continue  # `from vlmsearch import __version__`: see test_only_the_version...
            target = parts[1]
            if target not in LAYERS:
                continue
            if LAYERS[target] > own:
                bad.append(f"{path.relative_to(SRC)}:{line} imports {mod}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_only_the_version_is_imported_from_the_front_door() -> None:
    # the front door imports every layer (lazily), so a module that took a public name from
    # it would import upward through it
    bad = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "vlmsearch" and not node.level:
                names = {a.name for a in node.names}
                # `from vlmsearch import episode` is a submodule, not a front-door name
                if names - {"__version__"} - {m.name for m in _submodules()}:
                    bad.append(f"{path.relative_to(SRC)}:{node.lineno}")
    assert not bad, "import these from their home module, not from vlmsearch: " + ", ".join(bad)


def _submodules() -> list[Path]:
    return [p.with_suffix("") for p in SRC.iterdir() if p.suffix == ".py" or p.is_dir()]


def test_the_walker_sees_function_level_imports(tmp_path: Path) -> None:
    # the checker itself: an import inside a function is found
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from vlmsearch.study import store\n")
    tree = ast.parse(src.read_text())
    found = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert found == ["vlmsearch.study"]


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_no_module_over_800_lines(path: Path) -> None:
    # a hard limit, not a target: a module is kept small by giving it one job, and a file
    # split only to get under the cap is worse than one file (issue 26)
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= 800, f"{path.relative_to(SRC)} has {n} lines (limit 800): give each module one job"
