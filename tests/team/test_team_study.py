"""The team study (paired seeds, tables, figure), its CLI, and the team Gymnasium env."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.episode import run_episode
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.team_study import run_team_study, team_conditions


def test_conditions_k1_once_and_bad_specs() -> None:
    conds = team_conditions([1, 2], ["full", "periodic:3"], ["coordinated", "independent"])
    assert [c.robots for c in conds] == [1, 2, 2, 2, 2]
    for bad in (([0], ["full"], ["coordinated"]), ([2], ["periodic:0"], ["coordinated"]),
                ([2], ["full"], ["greedy"])):  # fmt: skip
        with pytest.raises(ConfigError):
            team_conditions(*bad)


def test_team_study_writes_tables_and_figure_k1_is_the_single_robot(tmp_path: Path) -> None:
    p = get_preset("quick")
    run_team_study(p, tmp_path, robots=(1, 2), sharings=("full", "none"), seeds=(0, 1))
    for name in ("trials.csv", "summary.csv", "paired.csv", "team_study.png", "config.json"):
        assert (tmp_path / name).exists()
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert len(rows) == 2 + 2 * 2 * 2
    backend = build_backend(BackendSpec().for_preset(p))
    for r in (r for r in rows if r["robots"] == "1"):
        single = run_episode(p, "eig", {}, int(r["seed"]), backend=backend)
        assert int(r["steps"]) == single.steps and int(r["vlm_queries"]) == single.vlm_queries
        assert r["correct"] == str(single.correct)
    two = [r for r in rows if r["robots"] == "2"]
    assert all(int(r["robot_steps"]) == 2 * int(r["steps"]) for r in two)
    assert {r["seed"] for r in two} == {"0", "1"}


def test_team_study_cli_bad_input_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = (
        ["--sharing", "gossip"],
        ["--robots", "0,2"],
        ["--robots", "x"],
        ["--preset", "quick", "--robots", "145"],
        ["--sharing", "periodic:0"],
    )
    for argv in bad:
        assert main(["team-study", *argv, "--out", str(tmp_path / "o")]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_team_gymnasium_env_passes_check_env() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import vlmsearch.env  # noqa: F401 (registers the envs)

    env = gymnasium.make("vlmsearch/TeamSearch-v0", preset="quick", robots=3)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=2)
    assert sorted(obs) == ["robot_0", "robot_1", "robot_2"]
    env.close()


@pytest.mark.parametrize(
    "argv",
    [
        ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random"],
        ["reproduce", "--quick"],
        ["sweep", "--preset", "quick", "--grid", "sensor.p_detect=0.5,0.9", "--trials", "1"],
    ],
)
def test_single_robot_studies_refuse_a_team_before_writing(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    assert main([*argv, "--set", "team.robots=2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vlmsearch study team" in err[0]
    assert not out.exists()


def test_the_episode_loop_runs_a_team() -> None:
    p = get_preset("quick").with_overrides(team={"robots": 2})
    r = run_episode(p, "eig", {}, 0)  # one loop for K robots (issue 26; it refused a team)
    assert r.robots == 2 and r.robot_steps == 2 * r.steps
