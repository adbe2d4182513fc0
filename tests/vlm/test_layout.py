"""The VLM layer by role: interfaces, the embedded model and the client transport are
separate parts that share only the front's protocol, errors, prices and pixel front end."""

from __future__ import annotations

import ast
import pkgutil
from pathlib import Path

import pytest

import vlmsearch.vlm as vlm

VLM = Path(vlm.__file__).resolve().parent
#: The parts that must not know one another, and what of the rest of vlm each may import.
PARTS = ("interfaces", "embedded", "client")
SHARED = {"base", "errors", "pricing", "pixels"}


def _imports(path: Path) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, module, imported names) of every vlmsearch import in `path` (any depth)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module, tuple(a.name for a in node.names)))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names]
    return [o for o in out if o[1].startswith("vlmsearch")]


@pytest.mark.parametrize("part", PARTS)
def test_each_part_imports_only_itself_and_the_shared_front(part: str) -> None:
    bad = []
    for path in sorted((VLM / part).rglob("*.py")):
        for line, mod, _ in _imports(path):
            parts = mod.split(".")
            if parts[:2] != ["vlmsearch", "vlm"] or len(parts) < 3:
                continue
            if parts[2] != part and parts[2] not in SHARED:
                bad.append(f"{path.relative_to(VLM)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_no_module_of_the_layer_imports_a_private_name_of_another() -> None:
    bad = []
    for path in sorted(VLM.rglob("*.py")):
        for line, mod, names in _imports(path):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{path.relative_to(VLM)}:{line} imports {private} from {mod}")
    assert not bad, "\n".join(bad)


def test_the_package_docstring_places_every_module() -> None:
    doc = vlm.__doc__ or ""
    names = [m.name for m in pkgutil.iter_modules(vlm.__path__)]
    assert {"interfaces", "embedded", "client", "serve", "quality", "pixels"} <= set(names)
    missing = [n for n in names if f"`{n}`" not in doc]
    assert not missing, f"say in vlmsearch.vlm's docstring where these belong: {missing}"
