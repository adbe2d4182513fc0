"""Traces are untrusted input: one-pass templates, bounded drawings, no blocking reads.

The hostile field values themselves are rows of the CLI table (section 3 of
tests/test_cli_reliability.py); what a browser makes of a payload is in test_browser.py.
"""

from __future__ import annotations

import base64
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlmsearch.config import get_preset
from vlmsearch.episode import EpisodeResult, trace_records
from vlmsearch.records import encode_occupancy
from vlmsearch.records._fields import TraceError
from vlmsearch.replay import replay_from_records
from vlmsearch.replay.html import fill_template
from vlmsearch.replay.team import (
    MAX_FRAME_PX,
    MAX_PAGE_PX,
    team_frames,
    write_team_gif,
    write_team_html,
)
from vlmsearch.replay.team_checks import is_team_trace


@pytest.fixture(scope="module")
def team() -> tuple[dict[str, Any], list[dict[str, Any]]]:
    from vlmsearch.episode import episode_trace, run_episode
    from vlmsearch.records.team_view import team_view

    preset = get_preset("quick").with_overrides(team={"robots": 2})
    header, steps = team_view(episode_trace(run_episode(preset, "eig", {}, 1, record_trace=True)))
    return json.loads(json.dumps(header)), json.loads(json.dumps(steps))


def test_templates_are_filled_in_one_pass() -> None:
    assert fill_template("A B", {"A": "B", "B": "x"}) == "B x"
    assert fill_template("__T__ __D__", {"__T__": "__D__", "__D__": "{}"}) == "__D__ {}"


def test_a_team_title_equal_to_a_placeholder_stays_the_title(
    team: tuple[dict[str, Any], list[dict[str, Any]]], tmp_path: Path
) -> None:
    header, steps = json.loads(json.dumps(team))
    header["result"]["sharing"] = "__DATA__ __LEGEND__ __PX__"
    page = write_team_html(header, steps, tmp_path / "t.html").read_text(encoding="utf-8")
    h3 = re.search(r"<h3>(.*?)</h3>", page, flags=re.S)
    assert h3 and "__DATA__ __LEGEND__ __PX__" in h3.group(1)
    assert page.count('id="team-data"') == 1 and page.count("<script") == 2
    blob = page.split('id="team-data">', 1)[1].split("</script>", 1)[0]
    assert len(json.loads(blob)["steps"]) == len(steps)


def test_team_data_block_cannot_be_closed_or_commented_out(
    team: tuple[dict[str, Any], list[dict[str, Any]]], tmp_path: Path
) -> None:
    header, steps = json.loads(json.dumps(team))
    header["scenario"]["candidates"][0]["attributes"]["color"] = "<!--<script></script>"
    page = write_team_html(header, steps, tmp_path / "t.html").read_text(encoding="utf-8")
    assert "<!--" not in page.split('id="team-data">', 1)[1].split("</script>", 1)[0]


def _big(team: tuple[dict[str, Any], list[dict[str, Any]]], side: int) -> Any:
    """The team trace moved onto a `side` x `side` grid (3 steps, robots in the corner)."""
    header, steps = json.loads(json.dumps(team))
    header["scenario"]["width"] = header["scenario"]["height"] = side
    header["preset"]["world"]["width"] = header["preset"]["world"]["height"] = side
    occ = encode_occupancy(np.full((side, side), 0.01))
    for s in steps[:3]:
        s["occupancy"] = occ
    return header, steps[:3]


def test_a_large_grid_shrinks_its_cells_instead_of_the_picture(
    team: tuple[dict[str, Any], list[dict[str, Any]]], tmp_path: Path
) -> None:
    header, steps = _big(team, 1000)
    page = write_team_html(header, steps, tmp_path / "big.html").read_text(encoding="utf-8")
    m = re.search(r'<canvas id="map" width="(\d+)" height="(\d+)"', page)
    assert m and 0 < int(m.group(1)) <= MAX_PAGE_PX and 0 < int(m.group(2)) <= MAX_PAGE_PX
    (frame,) = team_frames(header, steps, which=[2])  # only the frame asked for is drawn
    assert max(frame.shape[:2]) <= MAX_FRAME_PX
    assert write_team_gif(header, steps, tmp_path / "big.gif").stat().st_size > 0


def test_an_episode_trace_with_nan_built_in_memory_is_refused(episode: EpisodeResult) -> None:
    recs = json.loads(json.dumps(trace_records(episode)))
    recs[3]["H_sem"] = float("nan")
    with pytest.raises(TraceError, match="line 4: H_sem"):
        replay_from_records(recs)
    recs = json.loads(json.dumps(trace_records(episode)))
    recs[0]["scenario"]["candidates"][0]["style"] = [float("inf"), 1.0]
    with pytest.raises(TraceError, match="line 1: scenario candidate 0 style"):
        replay_from_records(recs)


def test_team_occupancy_that_is_not_base64_is_refused_before_writing(
    team: tuple[dict[str, Any], list[dict[str, Any]]], tmp_path: Path
) -> None:
    header, steps = json.loads(json.dumps(team))
    n = len(base64.b64decode(steps[1]["occupancy"]))
    steps[1]["occupancy"] = "!" * (4 * -(-n // 3))  # the right length, not base64
    with pytest.raises(TraceError, match="line 3: the occupancy map"):
        write_team_html(header, steps, tmp_path / "t.html")
    with pytest.raises(TraceError, match="line 3: the occupancy map"):
        write_team_gif(header, steps, tmp_path / "t.gif")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_never_read_as_a_trace(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.jsonl"
    os.mkfifo(fifo)
    assert not is_team_trace(fifo)
    code = (
        "import sys; from vlmsearch.cli import main; "
        f"sys.exit(main(['replay', {str(fifo)!r}, '--html', {str(tmp_path / 'o.html')!r}]))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    try:  # reading a FIFO with no writer blocks: the old reader hung here
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env
        )
    except subprocess.TimeoutExpired:
        pytest.fail("replay blocked reading a FIFO")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a regular file" in lines[0]
    assert not (tmp_path / "o.html").exists()
