"""Repository contracts: the README's test command is exactly what CI runs, after the lint,
format and type checks; the packaging metadata and the files a release needs."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Two commands for a fresh machine", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```bash\n(.+?)\n```", section)


def test_readme_has_two_commands() -> None:
    cmds = _readme_commands()
    assert len(cmds) == 2
    assert "pip install" in cmds[0] and "vlmsearch" in cmds[0]
    assert "pytest" in cmds[1]


def test_ci_runs_exactly_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert _readme_commands()[1] in ci


def _pyproject() -> dict[str, Any]:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_ci_lints_formats_and_type_checks_before_the_tests() -> None:
    lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    tests_at = lines.index(_readme_commands()[1])

    def at(prefix: str) -> int:
        hits = [i for i, ln in enumerate(lines) if ln.startswith(prefix)]
        assert hits, prefix
        return hits[0]

    ruff, fmt, mypy = (at(".venv/bin/ruff check"), at(".venv/bin/ruff format --check"),
                       at(".venv/bin/mypy"))  # fmt: skip
    assert max(ruff, fmt, mypy) < tests_at
    assert "README.md" in lines[fmt] and "docs" in lines[fmt]  # the Markdown code blocks too


def test_markdown_code_blocks_are_ruff_formatted() -> None:
    import shutil
    import subprocess
    import sys

    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed (the dev extra)")
    docs = sorted(str(p) for p in (ROOT / "docs").glob("*.md"))
    done = subprocess.run(
        [ruff, "format", "--check", str(ROOT / "README.md"), *docs],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_packaging_metadata() -> None:
    meta = _pyproject()
    project = meta["project"]
    assert not any(d.startswith("pydantic") for d in project["dependencies"])  # unused
    extras = project["optional-dependencies"]
    dev = {d.split(">")[0].split("<")[0].split("=")[0] for d in extras["dev"]}
    assert {"pytest", "ruff", "hypothesis", "scikit-learn", "mypy"} <= dev
    assert any(s.endswith("-stubs") or s.startswith("types-") for s in dev)
    assert "dev" in extras["all"][0]  # the README's test command installs the dev tools
    assert "mypy" in meta["tool"] and meta["tool"]["mypy"]["files"]
    assert "Documentation" in project["urls"]
    assert project["license"] == {"text": "MIT"}


def test_license_citation_and_changelog() -> None:
    license_text = (ROOT / "LICENSE").read_text()
    assert license_text.startswith("MIT License") and "2026 vlmsearch developers" in license_text
    cff = (ROOT / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in cff and "preferred-citation:" in cff
    assert "Balancing Exploration and Identification" in cff
    for name in ("Srivastava", "Diller", "Kumar", "Dames"):
        assert f"family-names: {name}" in cff
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## Unreleased" in changelog and "## 0.1.0" in changelog


def test_no_module_imports_pydantic_and_the_slow_marker_is_used() -> None:
    src = ROOT / "src" / "vlmsearch"
    assert not [p for p in src.rglob("*.py") if "pydantic" in p.read_text(encoding="utf-8")]
    tests = (ROOT / "tests").rglob("*.py")
    assert any("pytest.mark.slow" in p.read_text(encoding="utf-8") for p in tests)
