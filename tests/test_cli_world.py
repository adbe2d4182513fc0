from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vlmsearch import __version__
from vlmsearch.cli import main
from vlmsearch.world.attributes import PAPER_VOCABULARY, parse_description
from vlmsearch.world.scenario import is_hard_distractor


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out


def test_help_on_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    from vlmsearch.cli import COMMANDS, Group

    assert main(["--help"]) == 0
    paths = [[n] for n in COMMANDS]
    paths += [[n, s] for n, e in COMMANDS.items() if isinstance(e, Group) for s in e.commands]
    assert {("world", "scenario"), ("world", "render"), ("world", "demo")} <= set(map(tuple, paths))
    for path in paths:
        assert main([*path, "--help"]) == 0, path
    assert "Usage" in capsys.readouterr().out


@pytest.mark.parametrize("seed", range(0, 40, 7))
def test_scenario_json_obeys_hard_rule(seed: int, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario", "--preset", "paper", "--seed", str(seed), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"width", "height", "description", "target_id", "candidates"} <= set(d)
    desc = parse_description(d["description"], PAPER_VOCABULARY)
    target = d["candidates"][d["target_id"]]["attributes"]
    for c in d["candidates"]:
        if c["id"] != d["target_id"]:
            assert is_hard_distractor(c["attributes"], target, desc)


def test_render_writes_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out.png"
    args = ["render", "red striped triangle", "--blur", "0.4", "--seed", "3", "-o", str(out)]
    assert main(args) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (64, 64, 3)
    out2 = tmp_path / "again.png"
    assert main([*args[:-1], str(out2)]) == 0
    np.testing.assert_array_equal(img, np.asarray(Image.open(out2)))  # same seed, same pixels


@pytest.mark.parametrize(
    "args",
    [
        ["scenario", "--preset", "nope"],
        ["scenario", "--seed", "abc"],
        ["scenario", "--description", "red fuzzy triangle"],
        ["scenario", "--description", "red blue triangle"],
        ["scenario", "--hard-fraction", "2"],
        ["render", "red striped triangle", "--blur", "1.4", "-o", "x.png"],
        ["render", "red striped triangle", "--blur", "-0.1", "-o", "x.png"],
        ["render", "red wobbly triangle", "-o", "x.png"],
        ["render", "red triangle", "-o", "x.jpg"],
        ["scenario", "--bogus"],
        ["nosuchcommand"],
    ],
)
def test_user_mistakes_exit_2_with_one_line(
    args: list[str],
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vlmsearch: error:")
    assert len(err.splitlines()) == 1
    assert "Traceback" not in err


def test_demo(tmp_path: Path) -> None:
    assert main(["demo", "--out", str(tmp_path / "d")]) == 0
    assert (tmp_path / "d" / "candidates.png").exists()
