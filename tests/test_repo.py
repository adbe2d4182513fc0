"""Repository contracts: the README is a short front door whose example runs and whose links
resolve, its test command is exactly what CI runs, after the lint, format and type checks;
the packaging metadata and the files a release needs."""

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


#: The README is the front door; everything else lives in docs/ (issue 26).
README_MAX_LINES = 150


def test_readme_is_a_front_door_of_at_most_150_lines() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines; move detail to docs/"


def test_readme_python_example_runs_and_prints_what_it_says(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The README's one Python block runs as written; its trailing `# ...` comment lines are
    the output it prints."""
    blocks = re.findall(r"```python\n(.+?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) == 1
    code = blocks[0]
    expected = [ln[2:] for ln in code.splitlines() if ln.startswith("# ")]
    assert expected, "the example states its output in trailing comments"
    exec(compile(code, "README.md", "exec"), {"__name__": "readme_example"})
    assert capsys.readouterr().out.splitlines() == expected


def test_readme_links_and_picture_exist() -> None:
    text = (ROOT / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert any(t.endswith(".png") for t in local), "one picture"
    assert len(local) >= 10  # where to read on
    missing = [t for t in local if not (ROOT / t).is_file()]
    assert not missing, missing


def _table(path: Path, header: str) -> list[str]:
    lines = path.read_text().splitlines()
    start = lines.index(header)
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def test_readme_results_table_is_the_results_page_table() -> None:
    header = next(
        ln for ln in (ROOT / "README.md").read_text().splitlines() if ln.startswith("| condition")
    )
    readme = _table(ROOT / "README.md", header)
    assert len(readme) == 2 + 7  # the seven conditions of the paper study
    assert readme == _table(ROOT / "docs" / "results.md", header)


def test_development_page_gives_the_readme_commands() -> None:
    text = (ROOT / "docs" / "development.md").read_text()
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    block = re.findall(r"```bash\n(.+?)\n```", section, re.S)[0]
    assert block.splitlines() == _readme_commands()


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
