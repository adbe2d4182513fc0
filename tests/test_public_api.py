"""The public API (`import vlmsearch`) is what docs/api.md says, and it changes only on purpose.

Three records must agree: `vlmsearch.__all__`, the table at the top of docs/api.md, and
`tests/fixtures/public_api.txt` (each name with its kind and signature). A change to the
public surface is a deliberate edit of all three; rewrite the fixture with
``python tests/test_public_api.py > tests/fixtures/public_api.txt``.
"""

from __future__ import annotations

import importlib.util
import inspect
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import vlmsearch

ROOT = Path(__file__).resolve().parents[1]
API_DOC = ROOT / "docs" / "api.md"
SNAPSHOT = ROOT / "tests" / "fixtures" / "public_api.txt"
ROW = re.compile(r"^\| `([A-Za-z_]+)` \| .* \| `([a-z_.]+)` \|$")


def _doc_table() -> dict[str, str]:
    """The public table of docs/api.md: name -> home module."""
    section = API_DOC.read_text(encoding="utf-8").split("## Reference by module")[0]
    return {m[1]: m[2] for line in section.splitlines() if (m := ROW.match(line))}


def _describe(name: str, obj: Any) -> str:
    if inspect.isclass(obj):
        kind = "class"
    elif callable(obj):
        kind = "function"
    else:
        return f"{name}: {type(obj).__name__}"
    try:
        sig = str(inspect.signature(obj))
    except (TypeError, ValueError):  # pragma: no cover - a builtin without a signature
        sig = "(...)"
    # a default object's repr carries its address, which changes from run to run
    return f"{name}: {kind} {re.sub(r' at 0x[0-9a-f]+', '', sig)}"


def snapshot() -> str:
    names = sorted(n for n in vlmsearch.__all__ if n != "__version__")
    return "".join(_describe(n, getattr(vlmsearch, n)) + "\n" for n in names)


def test_all_matches_the_documented_table() -> None:
    table = _doc_table()
    assert sorted(table) == sorted(n for n in vlmsearch.__all__ if n != "__version__")
    assert sorted(vlmsearch.__all__) == sorted(["__version__", *vlmsearch._EXPORTS])
    homes = {n: t.partition(":")[0] for n, t in vlmsearch._EXPORTS.items()}
    assert table == homes


def test_every_public_name_resolves_and_matches_the_snapshot() -> None:
    got = snapshot()
    assert got == SNAPSHOT.read_text(encoding="utf-8"), (
        "the public API changed: if on purpose, update docs/api.md and rewrite "
        "tests/fixtures/public_api.txt with `python tests/test_public_api.py`"
    )


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        vlmsearch.nope  # noqa: B018
    assert "run_episode" in dir(vlmsearch)


def _python(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return out.stdout.strip()


def test_import_is_cheap() -> None:
    heavy = "{'numpy', 'pandas', 'gymnasium'}"
    code = f"import sys, vlmsearch; print(sorted({heavy} & set(sys.modules)))"
    assert _python(code) == "[]"


@pytest.mark.skipif(importlib.util.find_spec("gymnasium") is None, reason="needs gymnasium")
@pytest.mark.parametrize("order", ["vlmsearch, gymnasium", "gymnasium, vlmsearch"])
def test_importing_vlmsearch_registers_the_gymnasium_environments(order: str) -> None:
    code = (
        f"import {order}; "
        "e = gymnasium.make('vlmsearch/TargetSearch-v0'); "
        "print(e.spec.id, 'vlmsearch/TeamSearch-v0' in gymnasium.registry)"
    )
    assert _python(code) == "vlmsearch/TargetSearch-v0 True"


def test_the_api_page_example_runs() -> None:
    text = API_DOC.read_text(encoding="utf-8")
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(block, str(API_DOC), "exec"), {})  # our own docs page


def test_the_import_paths_outside_tests_rely_on_still_work() -> None:
    # DESIGN.md section 7: these paths stay, wherever the code behind them moves
    from vlmsearch.belief import SemanticBelief, SpatialBelief
    from vlmsearch.belief.semantic import identity_posterior, semantic_entropy
    from vlmsearch.planning import enumerate_paths

    pi, pi0 = identity_posterior([0.9, 0.2], 3)
    assert abs(float(sum(pi)) + pi0 - 1.0) < 1e-12
    assert semantic_entropy(pi, pi0, 3) > 0
    assert enumerate_paths((0, 0), 1, (3, 3)).shape == (3, 1, 2)
    assert SpatialBelief and SemanticBelief


if __name__ == "__main__":
    sys.stdout.write(snapshot())
