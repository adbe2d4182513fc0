"""Results claim what they are (issue 25 §2): the VLM a certificate names is the one it ran,
the library and the command line run one VLM per preset, caches key on all their inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.study.conditions import parse_condition
from vlmsearch.study.search_study import BackendSpec, build_backend
from vlmsearch.study.stop_calibration import (
    StopCalibration,
    load_stop_calibration,
    setting_of,
    stop_trajectories,
)

QUICK = get_preset("quick-wide-view").with_overrides(search={"t_max": 80})
#: The VLM constants of the issue's report: the certificate came out identical to the default.
WORSE_VLM = {"persistent_rate": 0.6, "lapse_degraded": 0.5}


# -- the stop certificate comes from the VLM the study runs ---------------------------------


def test_calibration_episodes_run_the_presets_vlm() -> None:
    cond = parse_condition("coverage")
    plain = stop_trajectories(QUICK, cond, episodes=3, executor="serial")
    worse = stop_trajectories(
        QUICK.with_overrides(vlm=WORSE_VLM), cond, episodes=3, executor="serial"
    )
    assert plain != worse  # before: both ran the profile's VLM, whatever the preset said


def test_the_certificate_names_the_vlm_it_ran() -> None:
    cond = parse_condition("coverage")
    plain = setting_of(QUICK, cond, "direct-score", BackendSpec(), None)["backend"]
    worse = QUICK.with_overrides(vlm=WORSE_VLM)
    other = setting_of(worse, cond, "direct-score", BackendSpec(), None)["backend"]
    assert plain["declared_model"] == build_backend(BackendSpec().for_preset(QUICK)).model
    assert other["declared_model"] == build_backend(BackendSpec().for_preset(worse)).model
    assert plain["declared_model"] != other["declared_model"]
    assert other["vlm"]["persistent_rate"] == 0.6


def _certificate(tmp: Path, backend: dict | None = None) -> Path:
    """A certificate for QUICK + coverage (the λ̂ is made up: only its setting matters here)."""
    setting = setting_of(QUICK, parse_condition("coverage"), "direct-score", BackendSpec(), None)
    if backend is not None:
        setting["backend"] = backend
    path = tmp / "stop.json"
    StopCalibration(0.2, 0.2, 0.9, setting, {"at_lam": {}}).save(path)
    return path


STUDY = ["search-study", "--preset", "quick-wide-view", "--set", "search.t_max=80",
         "--conditions", "coverage", "--trials", "1", "--stop", "risk:0.2", "--no-progress",
         "--executor", "serial"]  # fmt: skip


@pytest.mark.parametrize(
    "backend",
    [
        {"kind": "embedded", "model": None},  # as files were written before: no VLM identity
        "another declared model",
    ],
)
def test_search_study_refuses_a_certificate_of_another_vlm(
    backend: dict | str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if isinstance(backend, str):
        ident = BackendSpec().for_preset(QUICK).identity()
        backend = {**ident, "declared_model": "embedded-pixel-v2+00000000"}
    stop = _certificate(tmp_path, backend)
    out = tmp_path / "s"
    assert main([*STUDY, "--stop-calibration", str(stop), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error: "), err
    assert "another backend" in err[0] and "VLM" in err[0], err[0]
    assert not out.exists()


def test_search_study_refuses_a_certificate_when_a_vlm_field_changes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    stop = _certificate(tmp_path)
    out = tmp_path / "s"
    argv = [*STUDY, "--stop-calibration", str(stop), "--out", str(out)]
    assert main([*argv, "--set", "vlm.persistent_rate=0.6"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1 and not out.exists()
    assert main(argv) == 0  # the VLM it was made for
    assert load_stop_calibration(stop).spec in (out / "config.json").read_text()


# -- the library and the command line run one VLM per preset ---------------------------------


def _cli_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_library_and_command_line_run_one_vlm(capsys: pytest.CaptureFixture[str]) -> None:
    from vlmsearch.episode import default_backend, run_episode

    p = get_preset("paper")
    lib = run_episode(p, "eig", {"alpha": 0.5, "beta": 0.5}, seed=3)
    cli = _cli_json(["episode", "--preset", "paper", "--seed", "3", "--json"], capsys)
    for key in ("steps", "vlm_queries", "declared_id", "converged", "correct"):
        assert getattr(lib, key) == cli[key], key
    assert (lib.steps, lib.vlm_queries) == (232, 32)  # the CLI's (and the study's) numbers
    assert default_backend(p.vlm).model == build_backend(BackendSpec().for_preset(p)).model
    assert default_backend(p.vlm).model == "embedded-pixel-v2+c30aaa8a"


def test_library_and_command_line_run_one_vlm_for_a_team(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from vlmsearch.team.episode import run_team_episode

    p = get_preset("quick").with_overrides(team={"robots": 2})
    lib = run_team_episode(p, "eig", {}, 1)
    argv = ["episode", "--preset", "quick", "--set", "team.robots=2", "--seed", "1", "--json"]
    cli = _cli_json(argv, capsys)
    for key in ("steps", "vlm_queries", "declared_id", "declared_by"):
        assert getattr(lib, key) == cli[key], key
