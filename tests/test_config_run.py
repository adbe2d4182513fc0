"""A preset plus a seed determines a run: the `backend` and `planner` sections (issue 26).

The library (`run_episode(preset, seed=S)`) and the command line (`vlmsearch episode
--preset ... --seed S`) build one VLM (`vlm.query.build_vlm`) and one planner
(``planner.spec``) from the preset, so they give the same trajectory; the sections are
`--set` keys, round-trip through `to_dict`/`from_dict`, are left out of files while at their
defaults (a study folder written before them still resumes), and bad values are one line.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.config import (
    BackendConfig,
    PlannerConfig,
    Preset,
    apply_overrides,
    get_preset,
    override_keys,
)
from vlmsearch.episode import run_episode, trace_records
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.vlm.query import build_vlm

FIXTURE = Path(__file__).parent / "fixtures" / "arch2" / "search_study_v0"


def _cli_trace(tmp_path: Path, capsys: pytest.CaptureFixture[str], *argv: str) -> list[dict]:
    path = tmp_path / "cli.jsonl"
    assert main(["episode", *argv, "--trace", str(path), "--json"]) == 0
    capsys.readouterr()
    return [json.loads(line) for line in path.read_text().splitlines()]


def _positions(records: list[dict]) -> list[list[int]]:
    return [r["position"] for r in records[1:]]


def _untimed(record: dict) -> dict:
    """A trace record without its wall-clock fields (planning time differs run to run)."""
    out = {k: v for k, v in record.items() if not k.startswith("plan_ms")}
    if isinstance(out.get("result"), dict):
        out["result"] = _untimed(out["result"])
    return out


@pytest.mark.parametrize(
    "sets",
    [
        [],  # the defaults: eig with its own alpha/beta, the embedded VLM
        ["planner.spec=eig:alpha=1:beta=0", "backend.kind=embedded-ideal"],
        ["planner.spec=coverage", "vlm.persistent_rate=0.2"],
    ],
    ids=["defaults", "spatial-ideal", "coverage-persistent"],
)
def test_library_equals_cli_for_a_preset_and_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sets: list[str]
) -> None:
    seed = 4
    argv = ["--preset", "quick", "--seed", str(seed)]
    for item in sets:
        argv += ["--set", item]
    cli = _cli_trace(tmp_path, capsys, *argv)
    preset = apply_overrides(get_preset("quick"), sets)
    lib = trace_records(run_episode(preset, seed=seed, record_trace=True))
    assert _untimed(cli[0]) == _untimed(lib[0])  # declared id, steps, tokens, planner ...
    assert _positions(cli) == _positions(lib) and len(cli) > 2
    assert [_untimed(r) for r in cli[1:]] == [_untimed(r) for r in lib[1:]]  # every step
    assert cli[0]["preset"] == lib[0]["preset"] == preset.to_dict()


def test_planner_flag_is_an_alias_of_its_set_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flag = _cli_trace(tmp_path, capsys, "--preset", "quick", "--planner", "random")
    key = _cli_trace(tmp_path, capsys, "--preset", "quick", "--set", "planner.spec=random")
    assert [_untimed(r) for r in flag] == [_untimed(r) for r in key]
    assert flag[0]["planner"] == "random" and flag[0]["preset"]["planner"]["spec"] == "random"


def test_the_preset_backend_decides_the_vlm() -> None:
    ideal = apply_overrides(get_preset("quick"), ["backend.kind=embedded-ideal"])
    assert build_vlm(ideal).model.startswith("embedded-pixel-v2-ideal+")
    # the study path builds the same VLM from the preset (no flag of its own)
    spec = BackendSpec().for_preset(ideal)
    assert spec.kind == "embedded-ideal" and build_backend(spec).model == build_vlm(ideal).model
    # a spec's own field still overrides the preset's (the flags of today's commands)
    assert BackendSpec(kind="embedded").for_preset(ideal).kind == "embedded"
    paper = get_preset("paper")
    assert build_vlm(paper).model == build_backend(BackendSpec().for_preset(paper)).model


def test_sections_round_trip_and_stay_out_of_files_at_their_defaults() -> None:
    paper = get_preset("paper")
    d = paper.to_dict()
    assert "backend" not in d and "planner" not in d and "team" not in d
    assert Preset.from_dict(d) == paper
    other = dataclasses.replace(
        paper,
        backend=BackendConfig("openai", "gpt-4o", "http://localhost:8000/v1", "no-n"),
        planner=PlannerConfig("eig:alpha=0.25:beta=0.75"),
    )
    d = json.loads(json.dumps(other.to_dict()))
    assert d["backend"]["capabilities"] == "no-n" and d["planner"] == {"spec": other.planner.spec}
    assert Preset.from_dict(d) == other


def test_set_reaches_every_key_of_the_new_sections() -> None:
    keys = override_keys()
    for key in ("backend.kind", "backend.model", "backend.base_url", "backend.capabilities"):
        assert key in keys
    assert "planner.spec" in keys
    p = apply_overrides(
        get_preset("quick"),
        ["backend.kind=openai", "backend.model=m", "backend.model=none", "planner.spec=random"],
    )
    assert p.backend == BackendConfig("openai") and p.planner.name == "random"


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("backend.kind=no such", "backend.kind must be a backend name"),
        ("backend.base_url=http://x", "runs in-process"),
        ("backend.capabilities=no-n", "runs in-process"),
        ("backend.model=", "is blank"),
        ("planner.spec=:alpha=1", "planner.spec must be NAME"),
    ],
)
def test_bad_values_are_one_line_config_errors(item: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        apply_overrides(get_preset("quick"), [item])
    assert words in str(info.value) and "\n" not in str(info.value)


def test_the_library_refuses_what_set_cannot_write() -> None:
    with pytest.raises(ConfigError, match=r"backend\.model must be a non-blank"):
        BackendConfig(model=" m")
    with pytest.raises(ConfigError, match=r"planner\.spec must be NAME"):
        PlannerConfig("")


def test_unknown_planner_or_backend_is_one_line_on_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for item, words in (("planner.spec=nope", "unknown planner"), ("backend.kind=x", "backend")):
        out = tmp_path / "t.jsonl"
        assert main(["episode", "--preset", "quick", "--set", item, "--trace", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("vlmsearch: error:") and words in err[0]
        assert not out.exists()


def _fixture_argv(out: Path) -> list[str]:
    return [
        "search-study",
        "--preset",
        "quick-wide-view",
        "--trials",
        "1",
        "--conditions",
        "random,eig:alpha=1:beta=0",
        "--out",
        str(out),
        "--no-progress",
    ]


def test_a_study_folder_written_before_the_sections_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # written by vlmsearch before `backend`/`planner` existed (commit 85900df)
    out = tmp_path / "old"
    shutil.copytree(FIXTURE, out)
    before = (out / "trials.csv").read_bytes()
    assert main(_fixture_argv(out)) == 0
    assert "resumed; 0 new trials" in capsys.readouterr().out
    assert (out / "trials.csv").read_bytes() == before
    # a run today writes the same identity: the same preset and backend entries
    new = tmp_path / "new"
    assert main(_fixture_argv(new)) == 0
    capsys.readouterr()
    old_cfg, new_cfg = (json.loads((d / "config.json").read_text()) for d in (out, new))
    for key in ("backend", "conditions"):
        assert new_cfg[key] == old_cfg[key]
    # the preset too, but for the trial count: --trials is --set trials now, and the count
    # is how many trials a folder holds, not what they are (`study.store.identity`)
    assert {**new_cfg["preset"], "trials": 6} == old_cfg["preset"]
    assert new_cfg["preset"]["trials"] == new_cfg["trials"] == old_cfg["trials"] == 1
    assert (new / "trials.csv").read_bytes() == before
    # another backend is another study
    assert main([*_fixture_argv(out), "--set", "backend.kind=embedded-ideal"]) == 2
    assert "holds a different study" in (err := capsys.readouterr().err) and "embedded-ideal" in err


def test_more_trials_extend_a_study_folder_made_before(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "old"
    shutil.copytree(FIXTURE, out)
    before = (out / "trials.csv").read_text().splitlines()
    argv = [*_fixture_argv(out)]
    argv[argv.index("--trials") + 1] = "2"
    assert main(argv) == 0
    assert "resumed; 2 new trials" in capsys.readouterr().out  # one more per condition
    after = (out / "trials.csv").read_text().splitlines()
    assert len(after) == len(before) + 2 and set(before) <= set(after)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["trials"] == cfg["preset"]["trials"] == 2  # what the folder holds now
    assert cfg["created"] == json.loads((FIXTURE / "config.json").read_text())["created"]
    fresh = tmp_path / "fresh"  # the same as a run of two trials from the start
    argv[argv.index("--out") + 1] = str(fresh)
    assert main(argv) == 0
    capsys.readouterr()
    assert sorted((fresh / "trials.csv").read_text().splitlines()) == sorted(after)
    # fewer trials than it holds: nothing runs, nothing is refused, the count stays
    argv[argv.index("--out") + 1] = str(out)
    argv[argv.index("--trials") + 1] = "1"
    assert main(argv) == 0 and "resumed; 0 new trials" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["trials"] == 2


# -- the horizon's one home is search.horizon ------------------------------------------------


def test_horizon_flag_is_an_alias_of_search_horizon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flag = _cli_trace(tmp_path, capsys, "--preset", "quick", "--horizon", "2", "--seed", "1")
    key = _cli_trace(
        tmp_path, capsys, "--preset", "quick", "--set", "search.horizon=2", "--seed", "1"
    )
    assert [_untimed(r) for r in flag] == [_untimed(r) for r in key]
    assert flag[0]["preset"]["search"]["horizon"] == 2 and flag[0]["planner_params"] == {}
    # the planner plans over the preset's horizon: paths of two moves
    assert {len(r["path"]) for r in flag[1:] if r.get("path")} == {2}
    # and it applies to any planner (the view carries it), not only to eig
    rand = _cli_trace(
        tmp_path, capsys, "--preset", "quick", "--planner", "random", "--horizon", "2"
    )
    assert rand[0]["preset"]["search"]["horizon"] == 2


@pytest.mark.parametrize(
    "argv",
    [
        ["--planner", "eig:horizon=3"],
        ["--set", "planner.spec=eig:alpha=1:beta=0:horizon=3"],
    ],
)
def test_a_horizon_in_a_planner_spec_is_refused_with_the_set_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    out = tmp_path / "t.jsonl"
    assert main(["episode", "--preset", "quick", *argv, "--trace", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--set search.horizon=3" in err[0] and not out.exists()


def test_a_horizon_in_a_condition_or_planner_params_is_refused() -> None:
    from vlmsearch.study.conditions import parse_condition

    with pytest.raises(ConfigError, match=r"--set search\.horizon=3"):
        parse_condition("eig:alpha=1:beta=0:horizon=3")
    with pytest.raises(ConfigError, match=r"--set search\.horizon=4"):
        run_episode(get_preset("quick"), "eig", {"horizon": 4}, seed=0)


@pytest.mark.parametrize("command", ["search-study", "reproduce"])
def test_a_study_runs_and_records_the_preset_backend(
    command: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import vlmsearch.study.reproduce as rp

    tiny = rp.ReproduceSize(calibration_targets=60, interface_targets=6, trials=1, n_boot=20)
    monkeypatch.setattr(rp, "QUICK", tiny)
    out = tmp_path / "s"
    argv = {
        "search-study": _fixture_argv(out),
        "reproduce": ["reproduce", "--quick", "--out", str(out)],
    }[command]
    assert main([*argv, "--set", "backend.kind=embedded-ideal"]) == 0
    capsys.readouterr()
    cfg_path = out / "config.json" if command == "search-study" else out / "search" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    assert cfg["preset"]["backend"]["kind"] == "embedded-ideal"
    assert cfg["backend"]["kind"] == "embedded-ideal"  # what ran is what the preset says


def test_reproduce_lists_a_changed_late_section() -> None:
    from vlmsearch.study.reproduce import preset_overrides

    p = apply_overrides(get_preset("quick"), ["backend.kind=embedded-ideal", "team.robots=2"])
    assert preset_overrides(p) == ["team.robots=2", "backend.kind=embedded-ideal"]
