"""The replay page in a real browser: headless Chromium loads it, steps through it, plays it.

Chromium is driven from its command line only (no new Python packages): ``--dump-dom``
prints the DOM after the page's scripts ran (``--virtual-time-budget`` lets timers
fire without waiting in real time), and ``--screenshot`` saves a picture of the page
to ``test-artifacts/``. The viewer reads ``#step=N`` from the URL and mirrors its state in
the DOM, which is what these tests read back. Keyboard stepping and playback are
exercised by a copy of the page with a small script appended that presses keys.
"""

from __future__ import annotations

import html as htmllib
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.replay import Replay, load_trace, write_html

pytestmark = pytest.mark.browser

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def _find_chromium() -> str | None:
    explicit = os.environ.get("VLMSEARCH_CHROMIUM")
    if explicit:
        return explicit
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


CHROMIUM = _find_chromium()
if CHROMIUM is None:
    pytest.skip(
        "headless Chromium not found (apt-get install chromium, or set VLMSEARCH_CHROMIUM)",
        allow_module_level=True,
    )


def chromium(url: str, *args: str, profile: Path, budget_ms: int = 2000) -> str:
    """Run headless Chromium once on `url`; returns stdout (bounded to 60 s).

    Fails on any uncaught JavaScript error the page logs.
    """
    cmd = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-extensions",
        "--hide-scrollbars",
        "--enable-logging=stderr",  # page console messages go to stderr: errors are checked
        "--v=0",
        f"--user-data-dir={profile}",
        f"--virtual-time-budget={budget_ms}",
        *args,
        url,
    ]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail(f"chromium did not finish within 60 s on {url}")
    assert done.returncode == 0, done.stderr[-2000:]
    errors = [ln for ln in done.stderr.splitlines() if "CONSOLE" in ln and "Uncaught" in ln]
    assert not errors, f"JavaScript error in the replay page: {errors[0]}"
    return done.stdout


def body_state(dom: str) -> dict[str, str]:
    m = re.search(r"<body([^>]*)>", dom)
    assert m, "no <body> in the dumped DOM"
    return {k: htmllib.unescape(v) for k, v in re.findall(r'data-([\w-]+)="([^"]*)"', m.group(1))}


def posterior_rows(dom: str) -> dict[str, float]:
    # numbers only: the page's own script source (also in the DOM) has the same markup
    pairs = re.findall(r'class="post-row[^"]*" data-cell="([\w,]+)" data-pi="([-+0-9.eE]+)"', dom)
    return {cell: float(pi) for cell, pi in pairs}


def expected_rows(rep: Replay, t: int) -> dict[str, float]:
    post = rep.steps[t].posterior
    rows = {f"{c[0]},{c[1]}": float(p) for c, p in post.candidates}
    rows["none"] = float(post.undiscovered)
    return rows


@pytest.fixture(scope="module")
def page(trace_file: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Replay]:
    rep = load_trace(trace_file)
    out = write_html(rep, tmp_path_factory.mktemp("page") / "replay.html")
    return out, rep


@pytest.fixture
def profile(tmp_path: Path) -> Path:
    return tmp_path / "chromium-profile"


def _mid_step(rep: Replay) -> int:
    """A step after two or more discoveries, with a query, away from the start cell."""
    for t, s in enumerate(rep.steps):
        if len(s.posterior.candidates) >= 2 and s.position != rep.steps[0].position:
            return t
    return len(rep.steps) - 1


def test_step_from_url_frame_changes_and_bars_match(
    page: tuple[Path, Replay], profile: Path
) -> None:
    path, rep = page
    k = _mid_step(rep)
    assert k > 0
    states, rows = {}, {}
    for t in (0, k, len(rep.steps) - 1):
        dom = chromium(f"{path.as_uri()}#step={t}", "--dump-dom", profile=profile)
        states[t], rows[t] = body_state(dom), posterior_rows(dom)
        assert states[t]["ready"] == "1" and states[t]["step"] == str(t)
        x, y = rep.steps[t].position
        assert states[t]["position"] == f"{x},{y}"
        want = expected_rows(rep, t)
        assert rows[t].keys() == want.keys()
        for cell, pi in want.items():
            assert rows[t][cell] == pytest.approx(pi, rel=1e-12, abs=1e-15)
        assert f"step {t} / {len(rep.steps) - 1}" in dom
    frames = {states[t]["frame"] for t in states}
    assert len(frames) == 3, "the map must look different at different steps"


def _with_script(path: Path, script: str, name: str) -> Path:
    text = path.read_text(encoding="utf-8").replace(
        "</body>", f"<script>{script}</script></body>", 1
    )
    out = path.with_name(name)
    out.write_text(text, encoding="utf-8")
    return out


def test_keyboard_steps_and_space_plays(page: tuple[Path, Replay], profile: Path) -> None:
    path, rep = page
    press = "k => document.dispatchEvent(new KeyboardEvent('keydown', {key: k, bubbles: true}))"
    keys = _with_script(
        path,
        f"const press = {press}; ['ArrowRight','ArrowRight','ArrowRight','ArrowLeft']"
        ".forEach(press);",
        "keys.html",
    )
    state = body_state(chromium(f"{keys.as_uri()}#step=1", "--dump-dom", profile=profile))
    assert state["step"] == "3"  # 1 + 3 - 1
    play = _with_script(path, f"({press})(' ');", "play.html")
    dom = chromium(f"{play.as_uri()}#step=0", "--dump-dom", profile=profile, budget_ms=1500)
    state = body_state(dom)
    # 5 steps/s for ~1.5 s of virtual time: well past step 2, and bars follow the step
    assert int(state["step"]) >= 3
    t = int(state["step"])
    assert posterior_rows(dom) == pytest.approx(expected_rows(rep, t))


def test_screenshot_mid_episode(page: tuple[Path, Replay], profile: Path) -> None:
    from PIL import Image

    path, rep = page
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "replay_mid_episode.png"
    shot.unlink(missing_ok=True)
    k = _mid_step(rep)
    args: list[Any] = [f"--screenshot={shot}", "--window-size=1280,1000"]
    chromium(f"{path.as_uri()}#step={k}&truth=1", *args, profile=profile)
    with Image.open(shot) as im:
        assert im.size == (1280, 1000)
        # not a blank page: many distinct colours (map, bars, chart)
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 200
