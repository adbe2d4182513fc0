"""The replay pages of a map episode in headless Chromium: the walls are on the canvas."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.replay import load_trace, write_html

pytestmark = pytest.mark.browser

CHROMIUM = next((p for n in ("chromium", "chromium-browser") if (p := shutil.which(n))), None)
if CHROMIUM is None:
    pytest.skip("headless Chromium not found", allow_module_level=True)


def _body(url: str, profile: Path) -> dict[str, str]:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]
    cmd += [f"--user-data-dir={profile}", "--virtual-time-budget=2000", "--dump-dom", url]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    m = re.search(r"<body([^>]*)>", done.stdout)
    assert m
    return dict(re.findall(r'data-([\w-]+)="([^"]*)"', m.group(1)))


def test_episode_page_draws_the_walls(map_trace: Path, tmp_path: Path) -> None:
    rep = load_trace(map_trace)
    plan = rep.floor_plan
    assert plan is not None
    page = write_html(rep, tmp_path / "map.html", images=False)
    body = _body(page.as_uri() + "#step=40", tmp_path / "profile")
    assert (
        body["step"] == "40" and int(body["walls"]) == plan.shape[0] * plan.shape[1] - plan.n_free
    )
    cell, rgb = body["wall-pixel"].split(":")
    assert not plan.is_free(tuple(int(v) for v in cell.split(",")))
    assert rgb == "31,41,55"  # the wall colour, on the canvas
    assert int(body["view"]) >= 1


def test_team_page_draws_the_walls(
    walled_team_records: list[dict[str, Any]], tmp_path: Path
) -> None:
    from vlmsearch.replay.team import write_team_html
    from vlmsearch.replay.team_checks import read_team_trace

    path = tmp_path / "team.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in walled_team_records), encoding="utf-8")
    header, steps = read_team_trace(path)
    page = write_team_html(header, steps, tmp_path / "team.html")
    body = _body(page.as_uri() + "#step=3", tmp_path / "profile")
    assert int(body["walls"]) > 0 and body["wall-pixel"].endswith(":31,41,55")
