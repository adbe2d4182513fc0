"""calibrate-stop and --stop risk: certified threshold files, their checks and their use."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import parse_condition
from vlmsearch.study.stop_calibration import (
    CALIBRATION_SEED_BASE,
    StopCalibrationError,
    load_stop_calibration,
    run_stop_calibration,
)

QUICK = get_preset("quick-wide-view").with_overrides(search={"t_max": 80})


@pytest.fixture(scope="module")
def stop_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stop") / "stop.json"
    cal = run_stop_calibration(QUICK, parse_condition("coverage"), episodes=24, eps=0.2,
                               delta=0.2, executor="serial")  # fmt: skip
    cal.save(path)
    return path


def test_file_holds_threshold_evidence_and_setting(stop_file: Path) -> None:
    cal = load_stop_calibration(stop_file)
    assert 0.5 <= cal.lam < 1 and cal.eps == 0.2 and cal.delta == 0.2
    ev = cal.evidence
    assert ev["seeds"] == [CALIBRATION_SEED_BASE, CALIBRATION_SEED_BASE + 23]
    i = ev["lambdas"].index(cal.lam)
    assert ev["p_values"][i] <= 0.2 and all(p <= 0.2 for p in ev["p_values"][: i + 1])
    assert cal.setting["planner"] == "coverage" and cal.spec.startswith("risk:eps=0.2:lam=")


def test_study_uses_the_certified_threshold(stop_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["search-study", "--preset", "quick-wide-view", "--set", "search.t_max=80",
            "--conditions", "coverage", "--trials", "3", "--stop", "risk:0.2", "--stop-calibration",
            str(stop_file), "--out", str(out), "--no-progress", "--executor", "serial"]  # fmt: skip
    assert main(args) == 0
    stop = json.loads((out / "config.json").read_text())["preset"]["search"]["stop"]
    assert stop == load_stop_calibration(stop_file).spec


def test_a_certificate_holds_for_any_trial_count(stop_file: Path, tmp_path: Path) -> None:
    """A certificate is for a setting, not for a study's size: one written before the trial
    count left its setting (its preset records ``trials``) still matches any --trials."""
    data = json.loads(stop_file.read_text())
    assert "trials" not in data["setting"]["preset"]  # written today
    data["setting"]["preset"]["trials"] = QUICK.trials  # as every file written before did
    old = tmp_path / "old-stop.json"
    old.write_text(json.dumps(data))
    for i, extra in enumerate((["--trials", "2"], ["--set", "trials=1"], [])):
        out = tmp_path / f"s{i}"
        args = ["study", "search", "--preset", "quick-wide-view", "--set", "search.t_max=80",
                "--conditions", "coverage", "--stop", "risk:0.2", "--stop-calibration", str(old),
                "--out", str(out), "--no-progress", "--executor", "serial", *extra]  # fmt: skip
        assert main(args) == 0, extra


@pytest.mark.parametrize(
    "extra",
    [
        ["--conditions", "random", "--stop", "risk:0.2"],  # another planner
        ["--conditions", "coverage", "--stop", "risk:0.1"],  # another eps
        ["--conditions", "coverage", "--stop", "risk:0.2", "--set", "sensor.p_detect=0.8"],
        ["--conditions", "coverage,random", "--stop", "risk:0.2"],
    ],
)
def test_a_mismatched_stop_file_is_refused(
    stop_file: Path, tmp_path: Path, extra: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    args = ["search-study", "--preset", "quick-wide-view", "--set", "search.t_max=80",
            "--out", str(out), "--trials", "1", "--stop-calibration", str(stop_file),
            "--no-progress"]  # fmt: skip
    args += extra
    assert main(args) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        ["--eps", "0"],
        ["--eps", "1.5"],
        ["--eps", "nan"],
        ["--delta", "0"],
        ["--episodes", "5"],  # too few to certify anything at eps 0.05
        ["--planner", "nope"],
    ],
)
def test_calibrate_stop_bad_input(
    args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "stop.json"
    assert main(["calibrate-stop", "--preset", "quick-wide-view", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists()
    if "--episodes" in args:
        assert "at least 45" in err[0]


def test_corrupt_stop_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    for text in ("{", "[]", '{"format": "x"}',
                 '{"format": "vlmsearch.stop-calibration", "format_version": 1, "eps": NaN, '
                 '"delta": 0.1, "lam": 0.9, "setting": {}}'):  # fmt: skip
        bad.write_text(text)
        with pytest.raises(StopCalibrationError):
            load_stop_calibration(bad)
    with pytest.raises(StopCalibrationError, match="does not exist"):
        load_stop_calibration(tmp_path / "none.json")
    with pytest.raises(ConfigError):
        run_stop_calibration(QUICK, parse_condition("coverage"), episodes=100, eps=0.05,
                             delta=float("nan"))  # fmt: skip
