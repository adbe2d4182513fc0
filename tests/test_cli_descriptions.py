"""Free-form descriptions at the command line: parse, render, scenario, episode (end to end:
"the crimson stripy three-sided thing" finds the red striped triangle), search-study via
--set world.description, user vocabularies, the gym environment, and one-line errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vlmsearch.cli import main
from vlmsearch.errors import DescriptionError

GARDEN = str(Path(__file__).resolve().parent / "fixtures" / "vocabularies" / "garden.toml")
CRIMSON = "the crimson stripy three-sided thing"


def _one_error_line(capsys: pytest.CaptureFixture[str], fragment: str) -> None:
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_parse_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["parse", "red or orange, with dots", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["weights"] == {"color": {"red": 1.0, "orange": 1.0}, "pattern": {"dotted": 1.0}}
    assert out["crisp"] is False and out["parser"] == "embedded"
    assert main(["parse", CRIMSON, "--vocabulary", "paper"]) == 0
    assert "red striped triangle" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["find the thing"], "names no attribute"),
        (["red and blue"], "contradictory"),
        (["a striped solid square"], "contradictory"),
        (["orange triangle", "--vocabulary", "paper"], "outside vocabulary 'paper'"),
        (["red wobbly triangle"], "unknown word 'wobbly'"),
        (["red", "--parser", "magic"], "unknown parser"),
        (["red", "--vocabulary", "nowhere.toml"], "does not exist"),
    ],
)
def test_parse_bad_input_is_one_line_exit_2(
    args: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["parse", *args]) == 2
    _one_error_line(capsys, fragment)


def test_lenient_drops_unknown_words_with_a_warning(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["parse", "red wobbly triangle", "--lenient", "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["weights"] == {"color": {"red": 1.0}, "shape": {"triangle": 1.0}}
    assert "warning: dropped unknown word 'wobbly'" in cap.err


@pytest.mark.parametrize(
    "text",
    ["---vocab.toml", "[color]\nvalues = ['red', 'red']\n[shape]\nvalues=['star','circle']\n"],
)
def test_bad_vocabulary_file_at_the_cli(
    text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "x.png"
    assert main(["render", "red star", "--vocabulary", str(bad), "-o", str(out)]) == 2
    _one_error_line(capsys, str(bad))
    assert not out.exists()


def test_render_a_user_colour(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "teal.png"
    assert main(["render", "an aqua starfish", "--vocabulary", GARDEN, "-o", str(out)]) == 0
    assert "teal star" in capsys.readouterr().out
    img = np.asarray(Image.open(out))
    centre = img[28:36, 28:36].reshape(-1, 3).mean(axis=0)
    assert centre[1] > centre[0] + 60 and centre[2] > centre[0] + 60  # teal: green+blue, no red


def test_scenario_with_a_free_form_description(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["scenario", "--json", "--seed", "2", "--description"]
    assert main([*argv, CRIMSON]) == 0
    free = json.loads(capsys.readouterr().out)
    assert main([*argv, "red striped triangle"]) == 0
    assert json.loads(capsys.readouterr().out) == free
    target = free["candidates"][free["target_id"]]["attributes"]
    assert target == {"color": "red", "shape": "triangle", "pattern": "striped"}


def test_episode_with_the_crimson_stripy_three_sided_thing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    trace = tmp_path / "t.jsonl"
    argv = ["episode", "--description", CRIMSON, "--seed", "1", "--json", "--trace", str(trace)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    assert out["converged"] and out["correct"]
    header = json.loads(trace.read_text().splitlines()[0])
    assert header["task"]["description"] == {
        "color": "red",
        "shape": "triangle",
        "pattern": "striped",
    }
    target = header["scenario"]["candidates"][out["target_id"]]["attributes"]
    assert target == {"color": "red", "shape": "triangle", "pattern": "striped"}


def test_episode_with_a_weighted_description_and_a_user_vocabulary(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    trace = tmp_path / "t.jsonl"
    argv = ["episode", "--vocabulary", GARDEN, "--description", "the aqua or pink starfish",
            "--seed", "3", "--json", "--trace", str(trace)]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    header = json.loads(trace.read_text().splitlines()[0])
    assert header["task"]["description_weights"] == {
        "color": {"teal": 1.0, "pink": 1.0},
        "shape": {"star": 1.0},
    }
    target = header["scenario"]["candidates"][out["target_id"]]["attributes"]
    assert target["color"] in ("teal", "pink") and target["shape"] == "star"
    assert out["vlm_queries"] > 0 and out["failed_queries"] == 0


def test_episode_bad_description_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episode", "--description", "red and blue"]) == 2
    _one_error_line(capsys, "contradictory")
    assert main(["episode", "--set", "world.description=a wobbly thing"]) == 2
    _one_error_line(capsys, "unknown word 'wobbly'")


def test_search_study_with_set_description(tmp_path: Path) -> None:
    out = tmp_path / "study"
    assert main(["search-study", "--preset", "quick", "--trials", "2", "--conditions",
                 "coverage", "--executor", "serial", "--no-progress", "--out", str(out),
                 "--set", f"world.description={CRIMSON}"]) == 0  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    assert config["preset"]["world"]["description"] == CRIMSON
    with (out / "trials.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2


def test_gym_environment_takes_a_description() -> None:
    from vlmsearch.env import SearchEnv

    env = SearchEnv("quick", description=CRIMSON)
    env.reset(seed=0)
    assert env.task.description.as_dict() == {
        "color": "red",
        "shape": "triangle",
        "pattern": "striped",
    }
    with pytest.raises(DescriptionError, match="contradictory"):
        SearchEnv("quick", description="red and blue")
    gym = pytest.importorskip("gymnasium")
    from vlmsearch.env.gym import register_envs

    register_envs()
    g = gym.make("vlmsearch/TargetSearch-v0", preset="quick", description="not green, round")
    g.reset(seed=1)
    assert g.unwrapped.core.task.description.weights() == {
        "color": {"red": 1.0, "blue": 1.0},
        "shape": {"circle": 1.0},
    }


def test_search_study_bad_description_fails_before_any_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "study"
    assert main(["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random",
                 "--executor", "serial", "--no-progress", "--out", str(out),
                 "--set", "world.description=a red and blue thing"]) == 2  # fmt: skip
    _one_error_line(capsys, "contradictory")
    assert not out.exists()
