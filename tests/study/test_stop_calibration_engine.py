"""`calibrate-stop` and the stop study's calibration stage on the study engine (issue 26):
resume after kill -9 to the same certificate, a rerun for another ε reuses the episodes,
the folder's kind and identity."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vlmsearch.cli import main

SRC = Path(__file__).resolve().parents[2] / "src"
STOP = ["study", "calibrate-stop", "--preset", "quick-wide-view", "--set", "search.t_max=80",
        "--planner", "coverage", "--delta", "0.2", "--executor", "serial",
        "--no-progress"]  # fmt: skip


def _untimed(path: Path) -> dict:  # type: ignore[type-arg]
    """The certificate without its wall clock (the evidence's ``wall_s``)."""
    cal = json.loads(path.read_text())
    cal["evidence"].pop("wall_s")
    return cal  # type: ignore[no-any-return]


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def test_calibrate_stop_resumes_after_kill_9_to_the_same_certificate(tmp_path: Path) -> None:
    args = [*STOP, "--episodes", "60", "--eps", "0.2"]
    whole, out = tmp_path / "whole.json", tmp_path / "killed.json"
    assert main([*args, "--out", str(whole)]) == 0
    assert _lines(tmp_path / "whole.study" / "trials.jsonl") == 60
    log = tmp_path / "killed.study" / "trials.jsonl"
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    cmd = [sys.executable, "-m", "vlmsearch", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline and _lines(log) < 1:
        time.sleep(0.02)
    assert proc.poll() is None, "the calibration finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 1 <= _lines(log) < 60 and not out.exists()
    assert main([*args, "--out", str(out)]) == 0  # resumes, not refused
    assert _lines(log) == 60  # none repeated or lost
    assert _untimed(out) == _untimed(whole)


def test_another_eps_reuses_the_episodes(tmp_path: Path) -> None:
    out = tmp_path / "stop.json"
    assert main([*STOP, "--episodes", "24", "--eps", "0.2", "--out", str(out)]) == 0
    log = tmp_path / "stop.study" / "trials.jsonl"
    before = log.read_bytes()
    assert before.count(b"\n") == 24
    config = json.loads((tmp_path / "stop.study" / "config.json").read_text())
    assert config["study"] == "calibrate-stop" and config["seed"] == 1_000_000
    assert main([*STOP, "--episodes", "24", "--eps", "0.3", "--out", str(out)]) == 0
    assert log.read_bytes() == before  # ε and δ are not the episodes' identity
    assert json.loads(out.read_text())["eps"] == 0.3


def test_a_calibrate_stop_folder_holds_one_study(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "stop.json"
    assert main([*STOP, "--episodes", "24", "--eps", "0.2", "--out", str(out)]) == 0
    capsys.readouterr()
    other = [a if a != "coverage" else "random" for a in STOP]  # another planner
    assert main([*other, "--episodes", "24", "--eps", "0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different study" in err[0], err
    search = tmp_path / "s.study"  # the study folder of s.json
    argv = ["study", "search", "--preset", "quick", "--trials", "1", "--conditions", "random"]
    assert main([*argv, "--executor", "serial", "--no-progress", "-o", str(search)]) == 0
    capsys.readouterr()
    beside = tmp_path / "s.json"
    assert main([*STOP, "--episodes", "24", "--eps", "0.2", "--out", str(beside)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a search study" in err[0], err
    assert not beside.exists()


def test_the_stop_study_keeps_its_calibration_episodes_in_a_study_folder(tmp_path: Path) -> None:
    out = tmp_path / "ss"
    argv = ["study", "stop", "--preset", "quick", "--conditions", "random", "--trials", "1"]
    argv += ["--episodes", "20", "--eps", "0.5", "--executor", "serial", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    log = out / "stop" / "random.study" / "trials.jsonl"
    before = log.read_bytes()
    assert before.count(b"\n") == 20
    (out / "stop" / "random_eps0.5.json").unlink()  # the certificate is made again
    assert main([*argv, "--out", str(out)]) == 0
    assert log.read_bytes() == before  # from the episodes already run
    assert (out / "stop" / "random_eps0.5.json").exists()
