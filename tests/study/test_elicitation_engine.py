"""The interface study and `calibrate` on the study engine (issue 26): resume after kill -9,
executors, traces, the folder's kind and identity, and the unit's record."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from vlmsearch.cli import main

SRC = Path(__file__).resolve().parents[2] / "src"
IFACE = ["study", "interface", "--preset", "quick", "--n-boot", "50", "--no-sharp-twin"]
IFACE += ["--no-progress"]
CAL = ["study", "calibrate", "--preset", "quick", "--no-progress"]


def _answers(out: Path) -> pd.DataFrame:
    from vlmsearch.study.interface_answers import load_answers

    return load_answers(out).drop(columns=["latency_s"])  # wall clock


def _run_killed(argv: list[str], log: Path, at_least: int) -> int:
    """Start `argv` in a process, SIGKILL it once `log` has `at_least` lines; lines left."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    cmd = [sys.executable, "-m", "vlmsearch", *argv]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        if log.exists() and log.read_bytes().count(b"\n") >= at_least:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the study finished before it could be killed; make it longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return log.read_bytes().count(b"\n")


def test_interface_study_resumes_after_kill_9_to_the_same_files(tmp_path: Path) -> None:
    args = [*IFACE, "--n-targets", "40", "--executor", "serial"]
    args += ["--interfaces", "direct-score,sampling,verbal-topk"]
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    n = 40 * 3  # targets x interfaces: one trial each
    assert (whole / "trials.jsonl").read_bytes().count(b"\n") == n
    out = tmp_path / "killed"
    done = _run_killed([*args, "--out", str(out)], out / "trials.jsonl", 1)
    assert 1 <= done < n
    assert main([*args, "--out", str(out)]) == 0  # resumes, not refused
    assert (out / "trials.jsonl").read_bytes().count(b"\n") == n  # none repeated or lost
    assert (out / "metrics.csv").read_bytes() == (whole / "metrics.csv").read_bytes()
    assert _answers(out).equals(_answers(whole))


def test_calibrate_resumes_after_kill_9_to_the_same_file(tmp_path: Path) -> None:
    args = [*CAL, "--n-targets", "200", "--n-bins", "2"]
    whole, out = tmp_path / "whole.json", tmp_path / "killed.json"
    assert main([*args, "--out", str(whole)]) == 0
    done = _run_killed([*args, "--out", str(out)], tmp_path / "killed.study" / "trials.jsonl", 1)
    assert 1 <= done < 200
    assert main([*args, "--out", str(out)]) == 0
    a, b = (json.loads(p.read_text()) for p in (whole, out))
    a.pop("created"), b.pop("created")
    assert a == b


def test_executors_concurrency_and_traces_change_no_result(tmp_path: Path) -> None:
    args = [*IFACE, "--n-targets", "4", "--interfaces", "direct-score,sampling"]
    runs = {
        "serial": ["--executor", "serial"],
        "local": ["--executor", "local", "--workers", "2", "--save-traces"],
        "threads": ["--concurrency", "3"],
    }
    for name, extra in runs.items():
        assert main([*args, *extra, "--out", str(tmp_path / name)]) == 0
    first = (tmp_path / "serial" / "metrics.csv").read_bytes()
    for name in runs:
        assert (tmp_path / name / "metrics.csv").read_bytes() == first, name
        assert _answers(tmp_path / name).equals(_answers(tmp_path / "serial")), name
    traces = sorted((tmp_path / "local" / "traces" / "blur-uniform").iterdir())
    assert len(traces) == 4 * 2 and not (tmp_path / "serial" / "traces").exists()
    one = json.loads(traces[0].read_text())
    assert one["interface"] == "direct-score" and one["raw"] and "color" in one["answers"]
    answers = _answers(tmp_path / "local")
    row = answers[(answers["interface"] == "direct-score") & (answers["attribute"] == "color")]
    assert json.loads(row.iloc[0]["raw"]) == one["raw"]


def test_an_interface_folder_holds_one_study(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "i"
    assert main([*IFACE, "--n-targets", "4", "--interfaces", "direct-score", "-o", str(out)]) == 0
    capsys.readouterr()
    argv = [*IFACE, "--n-targets", "4", "--interfaces", "sampling", "-o", str(out)]
    assert main(argv) == 2  # other interfaces: another study, refused before any query
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the cost estimate
    assert err.startswith("vlmsearch: error:") and "different study" in err and "interfaces" in err
    search = tmp_path / "s"
    argv = ["study", "search", "--preset", "quick", "--trials", "1", "--conditions", "random"]
    assert main([*argv, "--executor", "serial", "--no-progress", "-o", str(search)]) == 0
    capsys.readouterr()
    assert main([*IFACE, "--n-targets", "4", "-o", str(search)]) == 2
    assert "search" in capsys.readouterr().err


def test_a_refit_reuses_the_calibration_answers(tmp_path: Path) -> None:
    out = tmp_path / "cal.json"
    assert main([*CAL, "--n-targets", "24", "--n-bins", "2", "--out", str(out)]) == 0
    log = tmp_path / "cal.study" / "trials.jsonl"
    before = log.read_bytes()
    assert before.count(b"\n") == 24
    assert main([*CAL, "--n-targets", "24", "--n-bins", "3", "--out", str(out)]) == 0
    assert log.read_bytes() == before  # the fit's settings are not the answers' identity
    assert json.loads(out.read_text())["n_bins"] == 3


def test_the_elicitation_trial_is_one_query_of_one_target() -> None:
    from vlmsearch.study.backends import BackendSpec
    from vlmsearch.study.elicitation import ElicitTask, InterfaceArm, TargetSpec
    from vlmsearch.study.engine import run_task
    from vlmsearch.study.interface_answers import collect_answers
    from vlmsearch.study.targets import make_target_set
    from vlmsearch.vlm import EmbeddedVLM
    from vlmsearch.vlm.interfaces import get_interface

    itf = get_interface("verbal-topk")
    task = ElicitTask(TargetSpec(5, "paper"), "blur-uniform", 7, BackendSpec(),
                      InterfaceArm(itf.name, itf), trial=3, seed=3)  # fmt: skip
    rec = run_task(task)
    assert (rec["condition"], rec["trial"], len(rec["rows"])) == ("verbal-topk", 3, 3)
    table = collect_answers(EmbeddedVLM(), [itf], make_target_set(5), seed=7)
    want = table[table["target_id"] == rec["rows"][0]["target_id"]].drop(columns="latency_s")
    got = pd.DataFrame(rec["rows"]).drop(columns="latency_s")
    assert got.reset_index(drop=True).equals(want.reset_index(drop=True))
