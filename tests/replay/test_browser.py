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
import json
import os
import re
import shutil
import subprocess
from collections.abc import Callable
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


# -- hostile traces: a payload in every string field stays text, and nothing runs ---------------

PAYLOADS = {
    "img": '<img src=x onerror="window.__pwned=1">',
    "script": "</script><script>window.__pwned=1</script>",
    "comment": "<!--<script>window.__pwned=1</script>",
    "svg": '<svg onload="window.__pwned=1"></svg>'
    '<iframe srcdoc="<script>parent.__pwned=1</script>">',
    # the templates' placeholders: a one-pass fill never fills a value again
    "placeholders": "__REPLAY_DATA__ __REPLAY_TRUTH__ __REPLAY_TITLE__ __DATA__ __TITLE__ "
    "__LEGEND__ __LAST__ __PX__ __PY__",
}
#: Appended to each page: records whether any payload ran (after load and the images' errors).
CHECK = (
    "window.addEventListener('load', () => setTimeout(() => "
    "{ document.body.dataset.pwned = window.__pwned ? '1' : '0'; }, 300));"
)
#: Keys whose string values must stay as they are for the file to be the same kind of trace.
KEEP = {"type", "format", "occupancy_encoding", "occupancy", "image_sha256"}
#: Objects keyed (and valued) by vocabulary names: renamed consistently, not overwritten.
NAMED = {"families", "description", "description_weights", "attributes"}


def _poison(records: list[dict[str, Any]], payload: str) -> list[dict[str, Any]]:
    """Every string the loader accepts as a string becomes `payload` (vocabulary names too,
    each made unique and renamed everywhere it is used, so the trace still validates)."""
    families = records[0].get("task", {}).get("vocabulary", {}).get("families", {})
    queries = [q for s in records[1:] for q in s.get("queries", []) if isinstance(q, dict)]
    attrs = {a for q in queries for a in (q.get("fused") or {})}
    rename = {}
    for i, a in enumerate(sorted(set(families) | attrs)):
        rename[a] = f"{payload} a{i}"
        for j, v in enumerate(families.get(a, [])):
            rename[v] = f"{payload} v{i}.{j}"
    for c in records[0].get("scenario", {}).get("candidates", []):
        for a, v in c["attributes"].items():
            rename.setdefault(a, f"{payload} a{len(rename)}")
            rename.setdefault(v, f"{payload} v{len(rename)}")

    def named(x: Any) -> Any:
        if isinstance(x, dict):
            return {rename.get(k, k): named(v) for k, v in x.items()}
        if isinstance(x, list):
            return [named(v) for v in x]
        if isinstance(x, str):
            return "|".join(rename.get(w, w) for w in x.split("|"))
        return x

    def walk(x: Any, key: str | None = None) -> Any:
        if isinstance(x, dict):
            if key in NAMED and all(isinstance(v, dict | list) for v in x.values()):
                return named(x)  # attribute -> values / value (a string description stays)
            return {k: v if k in KEEP else walk(v, k) for k, v in x.items()}
        if isinstance(x, list):
            return [walk(v, key) for v in x]
        return payload if isinstance(x, str) else x

    head = walk(records[0])
    if "task" in head:  # a dict of attribute -> value string: renamed, not overwritten
        head["task"]["description"] = named(records[0]["task"]["description"])
        head["planner_params"]["note"] = payload  # a free-form planner parameter
    steps = []
    for s in records[1:]:
        s = dict(s)
        if s.get("queries") and isinstance(s["queries"][0], dict):
            s["queries"] = [
                {
                    **q,
                    **{k: named(q[k]) for k in ("distributions", "fused", "weights") if q.get(k)},
                    "error": payload if q is s["queries"][0] else q.get("error"),
                }
                for q in s["queries"]
            ]
        steps.append(s)
    return [head, *steps]


def _render(records: list[dict[str, Any]], folder: Path) -> Path:
    from vlmsearch.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    trace, page = folder / "hostile.jsonl", folder / "hostile.html"
    trace.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    assert main(["replay", str(trace), "--html", str(page)]) == 0
    return page


def _check_page(page: Path, profile: Path, url_tail: str = "") -> str:
    checked = _with_script(page, CHECK, "checked.html")
    dom = chromium(checked.as_uri() + url_tail, "--dump-dom", profile=profile)
    state = body_state(dom)
    assert state.get("pwned") == "0", "a payload ran, or the page broke before the check"
    assert not re.search(r"<(img|svg|iframe)\b[^>]*(onerror|onload|srcdoc)", dom)
    return dom


@pytest.fixture(scope="module")
def team_records() -> list[dict[str, Any]]:
    from vlmsearch.config import get_preset
    from vlmsearch.episode import episode_trace, run_episode
    from vlmsearch.records.team_view import team_view

    preset = get_preset("quick").with_overrides(team={"robots": 2})
    header, steps = team_view(episode_trace(run_episode(preset, "eig", {}, 1, record_trace=True)))
    return json.loads(json.dumps([header, *steps]))


@pytest.mark.parametrize("kind", list(PAYLOADS))
def test_payload_in_every_episode_trace_string_stays_text(
    kind: str, trace_file: Path, tmp_path: Path, profile: Path
) -> None:
    payload = PAYLOADS[kind]
    records = [json.loads(line) for line in trace_file.read_text().splitlines()]
    poisoned = _poison(records, payload)
    rep = load_trace(_render(poisoned, tmp_path).with_name("hostile.jsonl"))  # it validates
    assert rep.description_text == rep.header.planner == rep.header.interface == payload
    page = tmp_path / "hostile.html"
    dom = _check_page(page, profile, f"#step={len(rep.steps) - 1}&truth=1")
    assert body_state(dom)["ready"] == "1"
    shown = htmllib.escape(payload, quote=False)  # how a text node is serialized
    sub = re.search(r'<div class="sub" id="subtitle">(.*?)</div>', dom, flags=re.S)
    assert sub and shown in sub.group(1)  # the description and the planner, as text
    assert dom.count(shown) >= 10  # panels, candidates table, VLM answers, ground truth
    title = re.search(r"<title>(.*?)</title>", dom, flags=re.S)
    assert title and shown in title.group(1)  # the preset name; no data filled into it


@pytest.mark.parametrize("kind", list(PAYLOADS))
def test_payload_in_every_team_trace_string_stays_text(
    kind: str, team_records: list[dict[str, Any]], tmp_path: Path, profile: Path
) -> None:
    payload = PAYLOADS[kind]
    page = _render(_poison(team_records, payload), tmp_path)
    dom = _check_page(page, profile, "#step=3")
    assert body_state(dom)["step"] == "3" and 'data-robot="1"' in dom
    heading = re.search(r"<h3>(.*?)</h3>", dom, flags=re.S)
    assert heading and htmllib.escape(payload, quote=False) in heading.group(1)
    assert re.search(r'<li data-cell="\d+,\d+" data-pi="', dom)  # the posterior is drawn


def test_the_check_sees_an_injected_payload(page: tuple[Path, Replay], profile: Path) -> None:
    """The harness itself: a payload that does reach an HTML parser is caught."""
    path, _ = page
    inject = f"document.body.insertAdjacentHTML('beforeend', {json.dumps(PAYLOADS['img'])});"
    bad = _with_script(path, inject + CHECK, "injected.html")
    assert body_state(chromium(bad.as_uri(), "--dump-dom", profile=profile))["pwned"] == "1"


def _tampered(page: Path, edit: Callable[[str, Any], None], name: str) -> Path:
    """A copy of the page whose embedded JSON blocks `edit(block, obj)` changed (past the
    loader: the viewer itself must never parse data as HTML)."""
    text = page.read_text(encoding="utf-8")
    for block in ("replay-data", "replay-truth"):
        m = re.search(rf'<script id="{block}" type="application/json">(.*?)</script>', text, re.S)
        assert m
        obj = json.loads(m.group(1))
        edit(block, obj)
        blob = json.dumps(obj).replace("<", "\\u003c")  # as the page embeds its data
        text = text[: m.start(1)] + blob + text[m.end(1) :]
    out = page.with_name(name)
    out.write_text(text, encoding="utf-8")
    return out


def test_strings_where_numbers_belong_stay_text(page: tuple[Path, Replay], profile: Path) -> None:
    path, rep = page
    bad = PAYLOADS["img"]

    def edit(block: str, obj: Any) -> None:
        if block == "replay-data":
            for k in ("alpha", "beta", "t_max", "horizon", "n_total", "eta"):
                obj["meta"][k] = bad
            for s in obj["steps"]:
                for q in s["queries"]:
                    q["query_index"] = q["blur"] = q["quality"] = bad
        else:
            obj["result"]["steps"] = bad
            for c in obj["scenario"]["candidates"]:
                c["id"] = bad

    t = len(rep.steps) - 1
    dom = _check_page(_tampered(path, edit, "tampered.html"), profile, f"#step={t}&truth=1")
    assert dom.count(htmllib.escape(bad, quote=False)) >= 3  # shown, as text
