"""The HTML viewer is one self-contained file whose embedded data round-trips."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.config import get_preset
from vlmsearch.episode import EpisodeResult, run_episode
from vlmsearch.replay import ReplayError, load_trace, render_html, replay_from_result, write_html


def embedded(page: str, block: str) -> Any:
    m = re.search(rf'<script id="{block}" type="application/json">(.*?)</script>', page, flags=re.S)
    assert m, f"no {block} block"
    return json.loads(m.group(1))


def test_page_is_self_contained(trace_file: Path) -> None:
    page = render_html(load_trace(trace_file))
    assert "http://" not in page and "https://" not in page and "//cdn" not in page
    assert not re.search(r"<link\b|@import|<iframe\b", page, flags=re.I)
    for attr in re.findall(r'\b(?:src|href)\s*=\s*["\']([^"\']*)', page, flags=re.I):
        assert attr.startswith(("data:", "#")), attr
    assert not re.search(r"<script[^>]+\bsrc\s*=", page, flags=re.I)
    assert not re.search(r"url\((?!\s*['\"]?data:)", page)
    assert page.count("<script") == page.count("</script>") == 3


def test_embedded_data_round_trips(trace_file: Path) -> None:
    rep = load_trace(trace_file)
    page = render_html(rep)
    data, truth = embedded(page, "replay-data"), embedded(page, "replay-truth")
    assert len(data["steps"]) == len(rep.steps)
    n_img = 0
    for got, want in zip(data["steps"], rep.steps, strict=True):
        queries = got.pop("queries")
        want_d = json.loads(json.dumps(want.to_dict()))
        assert got == {k: v for k, v in want_d.items() if k != "queries"}
        for q, wq in zip(queries, want_d["queries"], strict=True):
            assert q.pop("img") == n_img
            n_img += 1
            assert q == wq
    assert len(data["images"]) == n_img > 0
    assert all(u.startswith("data:image/png;base64,") for u in data["images"])
    meta = data["meta"]
    assert meta["shape"] == list(rep.shape) and meta["eta"] == rep.eta
    assert meta["description"] == rep.description and meta["has_occupancy"]
    # ground truth lives in its own block only
    assert truth["scenario"] == rep.ground_truth and truth["result"] == rep.result
    assert "scenario" not in meta["config"] and "result" not in meta["config"]
    assert "target_id" not in json.dumps(data)


def test_no_images_option_and_script_escaping(episode: EpisodeResult, tmp_path: Path) -> None:
    rep = replay_from_result(episode)
    rep.header.task["description_text"] = "</script><script>alert(1)</script>"
    page = render_html(rep, images=False)
    assert page.count("</script>") == 3  # the text was escaped inside the JSON
    data = embedded(page, "replay-data")
    assert data["images"] == [] and "not embedded" in data["meta"]["images_note"]
    assert data["meta"]["description_text"].startswith("</script>")


def test_write_html_checks_suffix_and_writes(episode: EpisodeResult, tmp_path: Path) -> None:
    rep = replay_from_result(episode)
    with pytest.raises(ReplayError, match=r"\.html"):
        write_html(rep, tmp_path / "replay.txt")
    out = write_html(rep, tmp_path / "sub" / "replay.html")
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert not list(out.parent.glob("*.tmp"))


def test_a_400_step_paper_episode_stays_small() -> None:
    res = run_episode(get_preset("paper"), "random", {}, 7, record_trace=True)
    assert res.steps == 400  # timed out: the longest episode the paper preset allows
    page = render_html(replay_from_result(res))
    assert len(page.encode("utf-8")) < 5_000_000


def test_templates_never_parse_data_as_html() -> None:
    from importlib import resources

    for name in ("viewer.html", "team_viewer.html"):
        src = resources.files("vlmsearch.replay").joinpath(name).read_text("utf-8")
        for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write", "eval("):
            assert sink not in src, (name, sink)
