"""--backend, --model, --base-url, --capabilities are aliases of `backend.*` (issue 26).

The flags go through `effective_preset` like every other `FLAG_KEYS` row, so a flag and
its `--set` key make the same preset, run the same VLM and write the same config.json.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.cli.options import FLAG_KEYS, effective_preset
from vlmsearch.config import get_preset

VLM_FLAGS = {
    "--backend": "backend.kind",
    "--model": "backend.model",
    "--base-url": "backend.base_url",
    "--capabilities": "backend.capabilities",
}


def test_the_vlm_flags_are_rows_of_flag_keys() -> None:
    assert {k: FLAG_KEYS[k] for k in VLM_FLAGS} == VLM_FLAGS


@pytest.mark.parametrize(
    ("flags", "sets"),
    [
        ({"backend": "embedded-ideal"}, ["backend.kind=embedded-ideal"]),
        ({"backend": "embedded", "model": "m"}, ["backend.model=m"]),
        (
            {"backend": "openai", "model": "m", "base_url": "http://x/v1", "capabilities": "no-n"},
            [
                "backend.kind=openai",
                "backend.model=m",
                "backend.base_url=http://x/v1",
                "backend.capabilities=no-n",
            ],
        ),
    ],
)
def test_a_vlm_flag_makes_the_preset_its_set_makes(
    flags: dict[str, object], sets: list[str]
) -> None:
    assert effective_preset("quick", None, **flags) == effective_preset("quick", sets)
    assert effective_preset("quick", None, **flags) != get_preset("quick")


def test_a_set_wins_over_a_vlm_flag_and_completes_it() -> None:
    p = effective_preset("quick", ["backend.kind=embedded-ideal"], backend="embedded")
    assert p.backend.kind == "embedded-ideal"
    # the URL alone is refused for the embedded VLM; with the --set kind it is the server
    both = effective_preset("quick", ["backend.kind=openai"], base_url="http://x/v1")
    assert both == effective_preset(
        "quick", ["backend.base_url=http://x/v1", "backend.kind=openai"]
    )


def _rows(path: Path) -> list[dict[str, str]]:
    """The trials without their wall-clock columns (planning time)."""
    with path.open(newline="") as fh:
        return [
            {k: v for k, v in r.items() if not k.startswith("plan_ms")} for r in csv.DictReader(fh)
        ]


def _config(out: Path) -> dict[str, object]:
    cfg = json.loads((out / "config.json").read_text())
    for key in [k for k in cfg if k == "created" or k.startswith("elapsed")]:
        cfg.pop(key)  # the wall clock
    if "calibration_path" in cfg:  # inside the output folder
        cfg["calibration_path"] = Path(str(cfg["calibration_path"])).name
    return cfg


_TINY = ["--preset", "quick", "--trials", "1", "--no-progress", "--executor", "serial"]
STUDIES = {
    "search": ["study", "search", *_TINY, "--conditions", "random"],
    "sweep": ["study", "sweep", *_TINY, "--conditions", "random", "--grid", "sensor.radius=0",
              "--no-calibrate"],
    "interface": ["study", "interface", "--preset", "quick", "--n-targets", "6", "--interfaces",
                  "direct-score", "--n-boot", "20", "--no-progress", "--workers", "1"],
    "team": ["study", "team", "--preset", "quick", "--trials", "1", "--robots", "2",
             "--sharing", "full", "--planning", "coordinated"],
}  # fmt: skip


@pytest.mark.parametrize("study", sorted(STUDIES))
def test_the_flag_and_its_set_write_one_config(
    study: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = STUDIES[study]
    flag, by_set, default = tmp_path / "flag", tmp_path / "set", tmp_path / "default"
    assert main([*argv, "--backend", "embedded-ideal", "--out", str(flag)]) == 0
    assert main([*argv, "--set", "backend.kind=embedded-ideal", "--out", str(by_set)]) == 0
    assert main([*argv, "--out", str(default)]) == 0
    capsys.readouterr()
    cfg = _config(flag)
    assert cfg == _config(by_set)
    assert cfg != _config(default)  # the flag did change the study
    # what ran, not only the preset (the team and interface studies record the model name)
    assert "ideal" in json.dumps({k: v for k, v in cfg.items() if k != "preset"})
    if study != "interface":
        assert _rows(flag / "trials.csv") == _rows(by_set / "trials.csv")


def test_reproduce_backend_is_backend_kind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import vlmsearch.study.reproduce as rp

    tiny = rp.ReproduceSize(calibration_targets=60, interface_targets=6, trials=1, n_boot=20)
    monkeypatch.setattr(rp, "QUICK", tiny)
    argv = ["reproduce", "--quick", "--preset", "quick", "--executor", "serial", "--no-progress"]
    flag, by_set = tmp_path / "flag", tmp_path / "set"
    assert main([*argv, "--backend", "embedded-ideal", "--out", str(flag)]) == 0
    assert main([*argv, "--set", "backend.kind=embedded-ideal", "--out", str(by_set)]) == 0
    capsys.readouterr()
    cfg = _config(flag / "search")
    assert cfg == _config(by_set / "search") and cfg["backend"]["kind"] == "embedded-ideal"
    assert cfg["preset"]["backend"]["kind"] == "embedded-ideal"


def _episode(argv: list[str], trace: Path, capsys: pytest.CaptureFixture[str]) -> tuple:
    capsys.readouterr()
    assert main(["episode", "--preset", "quick", "--seed", "2", "--json", "--trace", str(trace),
                 *argv]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    for k in [k for k in out if k.startswith("plan_ms") or k.endswith("_s")]:
        out.pop(k)  # the wall clock differs, the episode does not
    return out, json.loads(trace.read_text().splitlines()[0])["preset"]


def test_episode_backend_is_backend_kind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flag = _episode(["--backend", "embedded-ideal"], tmp_path / "f.jsonl", capsys)
    by_set = _episode(["--set", "backend.kind=embedded-ideal"], tmp_path / "s.jsonl", capsys)
    default = _episode([], tmp_path / "d.jsonl", capsys)
    assert flag == by_set
    assert flag[1]["backend"]["kind"] == "embedded-ideal" and "backend" not in default[1]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["study", "search", "--backend", "embedded", "--capabilities", "no-n"], "--capabilities"),
        (["study", "search", "--base-url", "http://x/v1"], "--base-url"),
        (["study", "sweep", "--grid", "sensor.radius=0", "--model", ""], "--model"),
        (["study", "interface", "--backend", "nope"], "unknown backend"),
        (["reproduce", "--capabilities", "no-x", "--backend", "openai"], "no-x"),
        (["episode", "--backend", "embedded-ideal", "--base-url", "http://x/v1"], "--base-url"),
    ],
)
def test_a_vlm_flag_mistake_is_one_line(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    extra = [] if argv[0] == "episode" else ["--out", str(out)]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error: ") and words in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("how", [["--backend", "openai"], ["--set", "backend.kind=openai"]])
def test_a_remote_episode_asks_first(
    how: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # nobody to ask
    argv = ["episode", "--preset", "quick", *how, "--base-url", "http://127.0.0.1:9/v1"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "127.0.0.1:9" in err[0] and "pass --yes" in err[-1]
