"""`--set SECTION.FIELD=VALUE` on every study command, through the real entry point.

Each command accepts it and records the effective preset; bad input is one stderr line,
exit 2 and nothing written; a search study resumed with another preset is refused.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import vlmsearch.study.reproduce as rp
from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.study.reproduce import ReproduceSize, preset_overrides

SETS = ["--set", "sensor.image_radius=0", "--set", "vlm.persistent_rate=0.1"]
TINY = ReproduceSize(calibration_targets=60, interface_targets=6, trials=1, n_boot=20)


def _argv(command: str, out: Path) -> list[str]:
    """The command, small and fast, writing under `out`."""
    return {
        "episode": ["episode", "--preset", "quick", "--trace", str(out / "trace.jsonl")],
        "search-study": ["search-study", "--preset", "quick", "--out", str(out)],
        "interface-study": ["interface-study", "--out", str(out)],
        "calibrate": ["calibrate", "--out", str(out / "calibration.json")],
        "reproduce": ["reproduce", "--quick", "--out", str(out)],
    }[command]


COMMANDS = ("episode", "search-study", "interface-study", "calibrate", "reproduce")

BAD = {
    "unknown key": "world.nope=1",
    "unknown section": "nope.x=1",
    "no value": "sensor.radius",
    "wrong type": "sensor.radius=x",
    "nan": "blur.low=nan",
    "dataclass rejects": "sensor.image_radius=5",
    "vlm out of range": "vlm.persistent_rate=2",
    "unknown vocabulary": "world.vocabulary=zzz",
}


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("vlmsearch: error: ")
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", list(BAD))
def test_bad_set_is_one_line_exit_2_and_writes_nothing(
    command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*_argv(command, out), "--set", BAD[case]]) == 2
    line = _one_error_line(capsys)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    if case == "unknown key":  # the line lists the valid keys of that section
        assert "world.width" in line and "world.appearance_jitter" in line
    if case == "unknown section":
        assert "world, sensor, blur, search, vlm" in line


@pytest.mark.parametrize("command", COMMANDS)
def test_set_help_lists_every_key(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*_argv(command, out), "--set", "help"]) == 0
    text = capsys.readouterr().out
    for key in ("world.appearance_jitter", "sensor.image_radius", "blur.high", "vlm.profile"):
        assert key in text
    assert not out.exists()


def test_help_names_the_sections(capsys: pytest.CaptureFixture[str]) -> None:
    for command in COMMANDS:
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "--set SECTION.FIELD=VALUE" in text and "--set help" in text, command
        assert "world, sensor, blur, search, vlm" in text, command


def test_episode_runs_the_effective_preset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trace = tmp_path / "trace.jsonl"
    argv = ["episode", "--preset", "quick", "--seed", "1", "--json", "--trace", str(trace)]
    assert main([*argv, *SETS]) == 0
    header = json.loads(trace.read_text().splitlines()[0])
    assert header["preset"]["sensor"]["image_radius"] == 0
    assert header["preset"]["vlm"]["persistent_rate"] == 0.1
    capsys.readouterr()
    # the camera sees only its own cell: fewer queries than with the default range
    assert main([*argv[:-2], "--set", "sensor.image_radius=1"]) == 0
    wide = json.loads(capsys.readouterr().out)
    assert main([*argv[:-2], "--set", "sensor.image_radius=0"]) == 0
    narrow = json.loads(capsys.readouterr().out)
    assert (narrow["vlm_queries"], narrow["steps"]) != (wide["vlm_queries"], wide["steps"])


def _search(out: Path, *sets: str) -> list[str]:
    argv = [
        "search-study",
        "--preset",
        "quick-wide-view",
        "--trials",
        "1",
        "--conditions",
        "random",
    ]
    return [*argv, "--executor", "serial", "--no-progress", "--out", str(out), *sets]


def test_search_study_records_and_resumes_only_the_same_preset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(_search(out, *SETS)) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["preset"]["sensor"]["image_radius"] == 0
    assert cfg["preset"]["vlm"]["persistent_rate"] == 0.1
    assert cfg["backend"]["vlm"] == cfg["preset"]["vlm"]  # the embedded VLM gets the section
    capsys.readouterr()

    assert main(_search(out, *SETS)) == 0  # the same --set resumes
    assert "resumed; 0 new trials" in capsys.readouterr().out

    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert main(_search(out, "--set", "sensor.image_radius=1")) == 2
    line = _one_error_line(capsys)
    assert "holds a different study" in line and "sensor.image_radius" in line
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    assert main(_search(out)) == 2  # no --set is a different preset too
    _one_error_line(capsys)


def test_search_study_folder_from_before_the_vlm_section_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "old"
    assert main(_search(out)) == 0
    path = out / "config.json"
    cfg = json.loads(path.read_text())
    # as an older vlmsearch wrote it: no vlm section, no image_radius / appearance_jitter
    del cfg["preset"]["vlm"], cfg["backend"]["vlm"]
    del cfg["preset"]["sensor"]["image_radius"], cfg["preset"]["world"]["appearance_jitter"]
    path.write_text(json.dumps(cfg))
    capsys.readouterr()
    assert main(_search(out)) == 0
    assert "resumed; 0 new trials" in capsys.readouterr().out
    assert main(_search(out, "--set", "vlm.persistent_rate=0.1")) == 2
    assert "vlm.persistent_rate" in _one_error_line(capsys)


def test_vlm_section_changes_the_backend_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["interface-study", "--preset", "wide-view", "--n-targets", "4", "--interfaces"]
    argv += ["direct-score", "--n-boot", "10", "--no-sharp-twin", "--no-progress"]
    models = {}
    for name, sets in (("default", []), ("persistent", ["--set", "vlm.persistent_rate=0.1"])):
        out = tmp_path / name
        assert main([*argv, "--out", str(out), *sets]) == 0
        cfg = json.loads((out / "config.json").read_text())
        models[name] = cfg["model"]
        assert cfg["preset"]["vlm"]["persistent_rate"] == (0.1 if sets else None)
    capsys.readouterr()
    assert models["default"] != models["persistent"]
    assert models["persistent"].startswith(models["default"])


def test_interface_study_and_calibrate_build_targets_from_the_preset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sets = ["--set", "world.image_size=32", "--set", "world.appearance_jitter=0.5"]
    out = tmp_path / "if"
    argv = ["interface-study", "--n-targets", "4", "--interfaces", "direct-score", "--n-boot"]
    assert main([*argv, "10", "--no-progress", "--out", str(out), *sets]) == 0
    cfg = json.loads((out / "config.json").read_text())
    for desc in cfg["targets"].values():
        assert desc["image_size"] == 32 and desc["appearance_jitter"] == 0.5
    assert cfg["preset"]["world"]["image_size"] == 32

    cal = tmp_path / "cal.json"
    argv = ["calibrate", "--n-targets", "60", "--no-progress", "--out", str(cal)]
    assert main([*argv, *sets, "--set", "vlm.persistent_rate=0.1"]) == 0
    meta = json.loads(cal.read_text())
    assert meta["image_size"] == 32 and meta["appearance_jitter"] == 0.5
    assert meta["preset"]["vlm"]["persistent_rate"] == 0.1
    assert "+" in meta["model"]  # the overridden embedded VLM has a model name of its own
    capsys.readouterr()


def test_blur_range_reaches_the_targets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "if"
    argv = ["interface-study", "--n-targets", "4", "--interfaces", "direct-score"]
    argv += ["--n-boot", "10", "--no-progress", "--out", str(out)]
    assert main([*argv, "--set", "blur.low=0.4", "--set", "blur.high=0.4"]) == 0
    assert json.loads((out / "config.json").read_text())["conditions"] == ["blur-0.4", "sharp"]
    capsys.readouterr()
    # a range the target sets cannot draw from is refused, not silently replaced
    other = tmp_path / "other"
    assert main([*argv[:-1], str(other), "--set", "blur.low=0.2"]) == 2
    assert "blur range [0.2, 1]" in _one_error_line(capsys)
    assert not other.exists()


def test_reproduce_uses_one_effective_preset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(rp, "QUICK", TINY)
    out = tmp_path / "r"
    argv = ["reproduce", "--quick", "--preset", "quick", "--executor", "serial", "--no-progress"]
    assert main([*argv, "--out", str(out), *SETS, "--set", "world.image_size=48"]) == 0
    search = json.loads((out / "search/config.json").read_text())["preset"]
    interface = json.loads((out / "interface/config.json").read_text())["preset"]
    calibration = json.loads((out / "calibration.json").read_text())["preset"]
    assert search == interface == calibration
    assert search["sensor"]["image_radius"] == 0 and search["vlm"]["persistent_rate"] == 0.1
    assert search["world"]["image_size"] == 48
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "sensor.image_radius=0" in report and "vlm.persistent_rate=0.1" in report
    capsys.readouterr()


def test_reproduce_set_trials_is_trials(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(rp, "QUICK", TINY)
    out = tmp_path / "r"
    argv = ["reproduce", "--quick", "--preset", "quick", "--executor", "serial", "--no-progress"]
    assert main([*argv, "--out", str(out), "--set", "trials=2"]) == 0
    assert json.loads((out / "search/config.json").read_text())["trials"] == 2
    capsys.readouterr()


def test_preset_overrides_lists_what_differs() -> None:
    p = get_preset("paper")
    assert preset_overrides(p) == []
    q = p.with_overrides(sensor={"image_radius": 0}, vlm={"persistent_rate": 0.2})
    assert preset_overrides(q) == ["sensor.image_radius=0", "vlm.persistent_rate=0.2"]
