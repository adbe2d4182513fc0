"""Each exported name has one home: exactly one module of the package lists it in `__all__`.

A newcomer looking for `MOVES` finds it in one place. The home is the module that defines
the name, or the package that publishes it from inside itself (`vlmsearch.belief` for
`SpatialBelief`); other modules may still import it for their own use, but they do not
export it again. Two exceptions: the front door `vlmsearch` (its table is the public API,
docs/api.md) and the import paths DESIGN.md section 7 promises to keep.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "vlmsearch"
#: DESIGN.md section 7: `from vlmsearch.belief.semantic import identity_posterior, ...`.
KEPT_PATHS = {
    ("vlmsearch.belief.semantic", "identity_posterior"),
    ("vlmsearch.belief.semantic", "semantic_entropy"),
}


def _module(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _exports() -> dict[str, list[str]]:
    listed: dict[str, list[str]] = defaultdict(list)
    for path in sorted(SRC.rglob("*.py")):
        mod = _module(path)
        if mod == "vlmsearch":
            continue
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            if isinstance(node, ast.AnnAssign):
                targets = [node.target]
            if any(getattr(t, "id", None) == "__all__" for t in targets) and node.value:
                for name in ast.literal_eval(node.value):
                    if (mod, name) not in KEPT_PATHS:
                        listed[name].append(mod)
    return listed


def test_every_exported_name_has_one_home() -> None:
    listed = _exports()
    assert len(listed) > 400  # the walker sees the package's exports
    twice = {name: mods for name, mods in sorted(listed.items()) if len(mods) > 1}
    assert not twice, f"{len(twice)} names exported by two or more modules: {twice}"


def test_the_front_door_names_resolve_to_their_home() -> None:
    import importlib

    import vlmsearch

    listed = _exports()
    for name, target in vlmsearch._EXPORTS.items():
        module, _, attr = target.partition(":")
        importlib.import_module(module)
        home = attr.split(".")[0]  # a registry's `register`: the registry's home
        assert listed.get(home) == [module], (name, listed.get(home))
