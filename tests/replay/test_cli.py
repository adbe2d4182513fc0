"""`vlmsearch replay` and `vlmsearch episode --replay/--gif`: outputs and exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.replay import load_trace
from vlmsearch.study.conditions import parse_condition
from vlmsearch.study.search_study import run_search_study


def test_replay_command_writes_html_and_gif(
    trace_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    html, gif = tmp_path / "r.html", tmp_path / "r.gif"
    argv = ["replay", str(trace_file), "--html", str(html), "--gif", str(gif)]
    assert main([*argv, "--max-frames", "5", "--fps", "2"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {html}" in out and f"wrote {gif}" in out
    assert html.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    with Image.open(gif) as im:
        assert im.n_frames == 5


def test_episode_writes_replay_and_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    html, gif, trace = tmp_path / "e.html", tmp_path / "e.gif", tmp_path / "e.jsonl"
    argv = ["episode", "--preset", "quick", "--planner", "coverage", "--seed", "5"]
    argv += ["--replay", str(html), "--gif", str(gif), "--max-frames", "4", "--trace", str(trace)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"wrote {html}" in out and f"wrote {gif}" in out
    rep = load_trace(trace)
    assert html.stat().st_size > 1000 and rep.header.planner == "coverage"
    with Image.open(gif) as im:
        assert im.n_frames == min(4, len(rep.steps))


def test_study_trial_traces_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    preset = get_preset("quick").with_overrides(search={"t_max": 30})
    run_search_study(
        preset,
        [parse_condition("coverage")],
        tmp_path / "study",
        trials=1,
        save_traces=True,
        progress=False,
        plot=False,
    )
    (trace,) = sorted((tmp_path / "study" / "traces").glob("*.jsonl"))
    html = tmp_path / "trial.html"
    assert main(["replay", str(trace), "--html", str(html)]) == 0
    assert html.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["replay", "{dir}/missing.jsonl", "--html", "{dir}/x.html"],
        ["replay", "{dir}/corrupt.jsonl", "--html", "{dir}/x.html"],
        ["replay", "{dir}/trace.txt", "--html", "{dir}/x.html"],
        ["replay", "{trace}"],
        ["replay", "{trace}", "--html", "{dir}/x.png"],
        ["replay", "{trace}", "--gif", "{dir}/x.html"],
        ["replay", "{trace}", "--gif", "{dir}/x.gif", "--max-frames", "1"],
        ["replay", "{trace}", "--gif", "{dir}/x.gif", "--stride", "0"],
        ["episode", "--preset", "quick", "--replay", "{dir}/x.txt"],
        ["episode", "--preset", "quick", "--gif", "{dir}/x.png"],
    ],
)
def test_bad_input_one_line_exit_2(
    argv: list[str], trace_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "corrupt.jsonl").write_text('{"type": "header"\n')
    (tmp_path / "trace.txt").write_text(trace_file.read_text())
    args = [a.format(dir=tmp_path, trace=trace_file) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vlmsearch: error:") and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "x.html").exists() and not (tmp_path / "x.gif").exists()
