"""Third-party plugins: a planner from another installed package runs as a study condition.

The package is installed the way pip leaves one on disk — the module plus a
``*.dist-info`` folder whose ``entry_points.txt`` declares the ``vlmsearch.planners``
group — into a folder put on ``PYTHONPATH``; nothing of ours is edited.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vlmsearch.planning import PLANNERS
from vlmsearch.registry import Registry

PLUGIN = textwrap.dedent(
    '''
    """A toy planner from outside vlmsearch: sweep east, then wrap one row north."""
    from vlmsearch.planning.base import PlanResult


    class EastwardPlanner:
        name = "eastward"

        def __init__(self, rows: int = 1) -> None:
            self.rows = rows

        def reset(self) -> None:
            pass

        def plan(self, view, rng):
            x, y = view.position
            w, h = view.shape
            if x + 1 < w:
                return PlanResult((1, 0))
            dy = 1 if y + self.rows < h else -1
            return PlanResult((-1 if x > 0 else 0, dy))
    '''
)


def install_plugin(site: Path) -> Path:
    pkg = site / "toy_eastward"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(PLUGIN)
    dist = site / "toy_eastward-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-eastward\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[vlmsearch.planners]\neastward = toy_eastward:EastwardPlanner\n"
    )
    (dist / "RECORD").write_text("")
    return site


def _env(site: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    return env


def test_plugin_planner_runs_as_a_search_study_condition(tmp_path: Path) -> None:
    site = install_plugin(tmp_path / "site")
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "vlmsearch.cli", "search-study", "--preset", "quick"]
    cmd += ["--conditions", "eastward:rows=2,random", "--trials", "2", "--out", str(out)]
    cmd += ["--executor", "serial", "--no-progress"]
    run = subprocess.run(cmd, env=_env(site), capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    with open(out / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["condition"] for r in rows] == ["eastward-rows=2"] * 2 + ["random"] * 2
    listing = subprocess.run(
        [sys.executable, "-m", "vlmsearch.cli", "list", "planners"],
        env=_env(site),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert listing.returncode == 0, listing.stderr
    assert "eastward" in listing.stdout and "toy-eastward" in listing.stdout


def test_registry_reads_entry_points_lazily(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = install_plugin(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    reg: Registry[object] = Registry("planner", "vlmsearch.planners")
    assert "eastward" in reg and reg.origin("eastward") == "plugin toy-eastward"
    planner = reg.make("eastward", rows=3)
    assert planner.rows == 3  # type: ignore[attr-defined]
    assert "eastward" not in PLANNERS._items or PLANNERS.origin("eastward").startswith("plugin")


def test_a_broken_plugin_is_skipped_with_a_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = tmp_path / "site"
    dist = site / "broken-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vlmsearch.planners]\nbroken = no_such_module:X\n")
    monkeypatch.syspath_prepend(str(site))
    reg: Registry[object] = Registry("planner", "vlmsearch.planners")
    with pytest.warns(RuntimeWarning, match="skipping planner plugin 'broken'"):
        names = reg.names()
    assert "broken" not in names
