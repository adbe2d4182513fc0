"""A CLI flag that sets a preset field is an alias of its `--set` key (issue 26, `FLAG_KEYS`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.cli.options import FLAG_KEYS, effective_preset, flag_sets, preset_keys
from vlmsearch.config import get_preset


def test_every_flag_names_a_real_set_key() -> None:
    keys = {k for k, _, _ in preset_keys(get_preset("paper"))}
    assert set(FLAG_KEYS.values()) <= keys
    assert flag_sets({"image_size": 32, "horizon": None}) == ["world.image_size=32"]
    with pytest.raises(KeyError):
        flag_sets({"not_a_flag": 1})


@pytest.mark.parametrize(
    ("flags", "sets"),
    [
        ({"horizon": 3}, ["search.horizon=3"]),
        ({"vocabulary": "default"}, ["world.vocabulary=default"]),
        ({"image_size": 32}, ["world.image_size=32"]),
        ({"interface": "verbal-top1"}, ["search.interface=verbal-top1"]),
        ({"hard_fraction": 0.25}, ["world.hard_fraction=0.25"]),
    ],
)
def test_a_flag_makes_the_preset_its_set_makes(flags: dict[str, object], sets: list[str]) -> None:
    assert effective_preset("quick", None, **flags) == effective_preset("quick", sets)
    assert effective_preset("quick", None, **flags) != get_preset("quick")


def test_an_explicit_set_wins_over_its_flag() -> None:
    p = effective_preset("quick", ["search.horizon=2"], horizon=4)
    assert p.search.horizon == 2


def test_episode_horizon_is_search_horizon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    outs, presets = [], []
    for i, extra in enumerate((["--horizon", "2"], ["--set", "search.horizon=2"])):
        trace = tmp_path / f"t{i}.jsonl"
        argv = ["episode", "--preset", "quick", "--seed", "4", "--json", "--trace", str(trace)]
        capsys.readouterr()
        assert main([*argv, *extra]) == 0
        outs.append(json.loads(capsys.readouterr().out.splitlines()[0]))
        presets.append(json.loads(trace.read_text().splitlines()[0])["preset"])
    assert presets[0] == presets[1] and presets[0]["search"]["horizon"] == 2
    for d in outs:  # the wall clock differs, the episode does not
        for k in [k for k in d if k.startswith("plan_ms") or k.endswith("_s")]:
            d.pop(k, None)
    assert outs[0] == outs[1]


def test_horizon_given_twice_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["episode", "--preset", "quick", "--planner", "eig:horizon=2", "--horizon", "3"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "give the horizon once" in err[0]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["episode", "--preset", "quick", "--interface", "nope"], "nope"),
        (["world", "scenario", "--vocabulary", "nope"], "nope"),
        (["study", "interface", "--vocabulary", "nope", "--set", "trials=2"], "vocabulary"),
        (["episode", "--preset", "quick", "--description", "red", "--vocabulary", "x"], "x"),
    ],
)
def test_a_bad_flag_value_is_one_line_naming_it(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error: ") and words in err[0]
    assert not err[0].startswith("vlmsearch: error: --set")  # not a key the user never typed
