"""Search study: files, summary, executor equivalence, kill-and-resume, reproduce."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import PAPER_CONDITIONS, parse_condition, parse_conditions
from vlmsearch.study.report import findings
from vlmsearch.study.search_study import run_search_study
from vlmsearch.study.trial import FAILURE_CLASSES, TIMING_FIELDS, TRIAL_FIELDS, failure_class

QUICK = get_preset("quick")
CONDS = parse_conditions("random,coverage,eig:0.5:0.5")


def test_paper_conditions() -> None:
    assert [c.key for c in PAPER_CONDITIONS] == [
        "random",
        "coverage",
        "eig-1-0",
        "eig-0.75-0.25",
        "eig-0.5-0.5",
        "eig-0.25-0.75",
        "eig-0-1",
    ]
    c = parse_condition("EIG:0.25:0.75")
    assert c.planner == "eig" and c.params_dict() == {"alpha": 0.25, "beta": 0.75}
    assert parse_condition("eig:alpha=0.25:beta=0.75") == c  # generic spec, same condition
    assert parse_condition("eig:beta=0.75:alpha=0.25") == c  # keys in any order
    bad_specs = (
        "eig:1:2:3",
        "eig:a:b",
        "eig:0:0",
        "eig:-1:1",
        "eig:gamma=1",
        "no-such-planner",
        "",
    )
    for bad in bad_specs:
        with pytest.raises(ConfigError):
            parse_conditions(bad)
    with pytest.raises(ConfigError, match="repeated"):
        parse_conditions("random,random")


def test_failure_classes() -> None:
    assert failure_class(True, True, True) == "correct"
    assert failure_class(True, False, True) == "declared_distractor"
    assert failure_class(False, False, True) == "timeout_target_seen"
    assert failure_class(False, False, False) == "timeout_target_unseen"


@pytest.fixture(scope="module")
def serial_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    run_search_study(QUICK, CONDS, out, trials=4, executor="serial", progress=False)
    return out


def test_study_writes_files_and_consistent_summary(serial_study: Path) -> None:
    out = serial_study
    for name in (
        "trials.csv",
        "trials.parquet",
        "summary.csv",
        "config.json",
        "outcomes.png",
        "timing.csv",
        "trials.jsonl",
    ):
        assert (out / name).exists(), name
    trials = pd.read_csv(out / "trials.csv")
    assert list(trials.columns) == list(TRIAL_FIELDS)
    assert len(trials) == 4 * len(CONDS)
    assert not trials.duplicated(["condition", "trial"]).any()
    assert set(trials["failure_class"]) <= set(FAILURE_CLASSES)
    # paired seeds: trial i has seed i in every condition
    assert (trials["seed"] == trials["trial"]).all()
    assert (trials["steps"] <= QUICK.search.t_max).all()
    assert (trials.loc[~trials["converged"], "steps"] == QUICK.search.t_max).all()
    timing = pd.read_csv(out / "timing.csv")
    assert list(timing.columns) == list(TIMING_FIELDS)
    summary = pd.read_csv(out / "summary.csv")
    for _, row in summary.iterrows():
        d = trials[trials["condition"] == row["condition"]]
        assert row["converged_rate"] == pytest.approx(d["converged"].mean())
        assert row["correct_rate"] == pytest.approx(d["correct"].mean())
        steps = np.where(d["converged"], d["steps"], QUICK.search.t_max)
        assert row["mean_time"] == pytest.approx(steps.mean())
        assert row["time_ci_low"] <= row["mean_time"] <= row["time_ci_high"]
        assert row["mean_vlm_queries"] == pytest.approx(d["vlm_queries"].mean())
        total = sum(row[f"rate_{fc}"] for fc in FAILURE_CLASSES)
        assert total == pytest.approx(1.0)
    config = json.loads((out / "config.json").read_text())
    assert config["package_version"] and config["trials"] == 4
    assert config["preset"]["name"] == "quick"


def test_local_pool_gives_identical_trials_csv(serial_study: Path, tmp_path: Path) -> None:
    run_search_study(QUICK, CONDS, tmp_path, trials=4, executor="local", workers=2, progress=False)
    assert (tmp_path / "trials.csv").read_bytes() == (serial_study / "trials.csv").read_bytes()


@pytest.mark.ray
def test_ray_gives_identical_trials_csv(serial_study: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the optional ray extra is not installed")
    run_search_study(
        QUICK, CONDS, tmp_path, trials=4, executor="ray", workers=2, progress=False, plot=False
    )
    assert (tmp_path / "trials.csv").read_bytes() == (serial_study / "trials.csv").read_bytes()


def _cli(out: Path) -> list[str]:
    return [
        sys.executable, "-m", "vlmsearch.cli", "search-study", "--preset", "quick",
        "--trials", "6", "--conditions", "random,eig:0.5:0.5", "--executor", "serial",
        "--no-progress", "--out", str(out),
    ]  # fmt: skip


def test_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    ref, run = tmp_path / "ref", tmp_path / "run"
    assert subprocess.run(_cli(ref), capture_output=True, timeout=300).returncode == 0
    proc = subprocess.Popen(_cli(run), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = run / "trials.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.01)
    killed = proc.poll() is None
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert killed, "the study finished before it could be killed; make it longer"
    done_before = log.read_bytes().count(b"\n")
    assert 3 <= done_before < 12
    again = subprocess.run(_cli(run), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "resumed" in again.stdout
    assert (run / "trials.csv").read_bytes() == (ref / "trials.csv").read_bytes()
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert len(lines) == 12 and len({(r["condition"], r["trial"]) for r in lines}) == 12


def test_rerun_with_other_arguments_is_refused(serial_study: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    # another seed (more --trials would extend the folder: tests/test_config_run.py)
    args = ["search-study", "--preset", "quick", "--trials", "4", "--seed", "1", "--out",
            str(serial_study), "--conditions", "random,coverage,eig:0.5:0.5",
            "--no-progress"]  # fmt: skip
    assert main(args) == 2
    assert "different study" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [
        ["--conditions", "eig:1:2:3"],
        ["--trials", "0"],
        ["--interface", "telepathy"],
        ["--executor", "slurm"],
        ["--backend", "magic"],
        ["--replay"],
    ],
)
def test_search_study_bad_input_exits_2(args: list[str], tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["search-study", "--out", str(tmp_path / "x"), "--no-progress", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vlmsearch: error:") and len(err.splitlines()) == 1


def _summary(conv: list[float], cands: list[float], queries: list[float]) -> pd.DataFrame:
    keys = ["random", "eig-1-0", "eig-0.75-0.25", "eig-0.5-0.5", "eig-0.25-0.75", "eig-0-1"]
    return pd.DataFrame(
        {
            "condition": keys,
            "converged_rate": conv,
            "accuracy_among_converged": [1.0, 0.95, 0.9, 0.92, 0.9, 0.91],
            "mean_candidates_discovered": [5.0, *cands],
            "mean_vlm_queries": [20.0, *queries],
        }
    )


def test_findings_verdicts() -> None:
    good = findings(
        _summary([0.2, 0.8, 0.85, 0.9, 0.9, 0.8], [8, 7.5, 7, 6.5, 6], [16, 15, 14, 13.5, 13])
    )
    assert [v for _, v, _ in good] == ["holds"] * 4
    bad = findings(_summary([0.7, 0.75, 0.8, 0.8, 0.8, 0.8], [6, 7, 6, 8, 7], [13, 16, 14, 15, 17]))
    verdicts = [v for _, v, _ in bad]
    assert (
        verdicts[0] == "weak" and verdicts[1] == "does not hold" and verdicts[2] == "does not hold"
    )


def test_differences_explain_random_gap() -> None:
    from vlmsearch.study.report import differences

    s = _summary([0.6, 1, 1, 1, 1, 1], [7, 6.5, 6, 5.5, 5], [16, 15, 14, 13, 12])
    s["rate_timeout_target_unseen"] = [0.35, 0, 0, 0, 0, 0]
    s["rate_timeout_target_seen"] = [0.05, 0, 0, 0, 0, 0]
    notes = differences(s)
    assert any("35 % timed out without ever seeing the target" in n for n in notes)
    s.loc[0, "converged_rate"] = 0.25
    assert not any(n.startswith("Random") for n in differences(s))


def test_reproduce_quick_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--trials", "2", "--no-progress", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    for needle in (
        "interface/interfaces.png",
        "search/outcomes.png",
        "(paper 20.0 %)",
        "qualitative findings",
        "direct-score",
    ):
        assert needle in report, needle
    for f in ("calibration.json", "interface/metrics.csv", "search/trials.csv"):
        assert (out / f).exists(), f


def test_search_study_through_openai_client_then_replay_from_cache(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The real-VLM path (openai client over HTTP to `vlmsearch serve`'s app), then replay."""
    from vlmsearch.vlm.serve.server import ServerThread, create_app

    cache = tmp_path / "responses.sqlite"
    # the served embedded VLM has the default profile: a preset without a vlm section
    common = ["search-study", "--preset", "quick-wide-view", "--trials", "1", "--conditions",
              "eig:0.5:0.5", "--executor", "serial", "--no-progress", "--backend", "openai",
              "--model", "embedded-pixel-v2", "--cache", str(cache), "--yes"]  # fmt: skip
    with ServerThread(create_app()) as srv:
        assert main([*common, "--base-url", srv.base_url, "--out", str(tmp_path / "live")]) == 0
    out = capsys.readouterr().out
    assert "VLM usage:" in out and "requests" in out
    # the server is gone: the replay answers from the cache alone, and identically
    assert main([*common, "--replay", "--out", str(tmp_path / "replay")]) == 0
    live = (tmp_path / "live" / "trials.csv").read_bytes()
    assert live == (tmp_path / "replay" / "trials.csv").read_bytes()
    embedded = tmp_path / "embedded"
    run_search_study(get_preset("quick-wide-view"), parse_conditions("eig:0.5:0.5"), embedded,
                     trials=1, executor="serial", progress=False, plot=False)  # fmt: skip
    # the embedded VLM behind HTTP answers exactly as in-process
    assert live == (embedded / "trials.csv").read_bytes()


def test_search_study_with_calibration_file(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from vlmsearch.study.calibration_study import run_calibration
    from vlmsearch.vlm.embedded.model import EmbeddedVLM

    cal_path = tmp_path / "calibration.json"
    run_calibration(EmbeddedVLM(), "direct-score", n_targets=120).save(cal_path)
    out = tmp_path / "s"
    args = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "eig:0.5:0.5",
            "--executor", "serial", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main([*args, "--calibration", str(cal_path)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["calibration_path"] == str(cal_path)
    assert {a["name"] for a in config["calibration"]["attributes"]} == {"color", "shape", "pattern"}
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    capsys.readouterr()
    assert main([*args[:-1], str(tmp_path / "s2"), "--calibration", str(bad)]) == 2
    assert "cannot read calibration" in capsys.readouterr().err
