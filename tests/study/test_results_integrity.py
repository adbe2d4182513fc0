"""Results claim what they are (issue 25 §2): the VLM a certificate names is the one it ran,
the library and the command line run one VLM per preset, caches key on all their inputs."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.conditions import parse_condition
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
    # the CLI's (and the study's) numbers: the refit `paper` preset (issue 30; seed 3 times
    # out); 328 / 38 with the first fit (`paper-v1`), 232 / 32 before the fixed-order
    # numerics (issue 25)
    assert (lib.steps, lib.vlm_queries) == (400, 29)
    assert default_backend(p.vlm).model == build_backend(BackendSpec().for_preset(p)).model
    assert default_backend(p.vlm).model == "embedded-pixel-v2+41805438"


def test_library_and_command_line_run_one_vlm_for_a_team(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from vlmsearch.episode import run_episode

    p = get_preset("quick").with_overrides(team={"robots": 2})
    lib = run_episode(p, "eig", {}, 1)  # the one loop, any K
    argv = ["episode", "--preset", "quick", "--set", "team.robots=2", "--seed", "1", "--json"]
    cli = _cli_json(argv, capsys)
    for key in ("steps", "vlm_queries", "declared_id", "declared_by"):
        assert getattr(lib, key) == cli[key], key


# -- stop-study: every cache keyed by all of its inputs -------------------------------------


def test_a_stop_certificate_cache_hits_only_for_all_of_its_inputs(tmp_path: Path) -> None:
    from vlmsearch.study.stop_study import _cached

    cond = parse_condition("coverage")
    setting = setting_of(QUICK, cond, "direct-score", BackendSpec(), None)
    path = tmp_path / "c.json"
    StopCalibration(0.1, 0.1, 0.97, setting, {"n_episodes": 20}).save(path)
    assert _cached(path, setting, 0.1, 0.1, 20) is not None
    assert _cached(path, setting, 0.1, 0.01, 20) is None  # another δ
    assert _cached(path, setting, 0.1, 0.1, 40) is None  # another episode count
    assert _cached(path, setting, 0.05, 0.1, 20) is None  # another ε
    worse = setting_of(QUICK.with_overrides(vlm=WORSE_VLM), cond, "direct-score",
                       BackendSpec(), None)  # fmt: skip
    assert _cached(path, worse, 0.1, 0.1, 20) is None  # another VLM
    assert _cached(tmp_path / "none.json", setting, 0.1, 0.1, 20) is None


STOP = ["stop-study", "--preset", "quick-wide-view", "--set", "search.t_max=80", "--conditions",
        "coverage", "--trials", "2", "--eps", "0.2", "--no-progress"]  # fmt: skip


@pytest.fixture(scope="module")
def stop_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stop") / "st"
    assert main([*STOP, "--episodes", "24", "--delta", "0.2", "--out", str(out)]) == 0
    return out


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_stop_study_reruns_with_other_numbers_are_refused(
    stop_study: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _snapshot(stop_study)
    capsys.readouterr()
    argv = [*STOP, "--episodes", "40", "--delta", "0.01", "--out", str(stop_study)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different study" in err[0], err
    assert "episodes" in err[0] and "delta" in err[0], err[0]
    assert _snapshot(stop_study) == before
    assert main([*STOP, "--episodes", "24", "--delta", "0.2", "--out", str(stop_study)]) == 0


def test_stop_study_of_an_older_version_recalibrates_for_new_numbers(
    stop_study: Path, tmp_path: Path
) -> None:
    import shutil

    out = tmp_path / "old"
    shutil.copytree(stop_study, out)
    (out / "config.json").unlink()  # as written before stop studies had one,
    shutil.rmtree(out / "stop" / "coverage.study")  # or their calibration a study folder
    old = load_stop_calibration(out / "stop" / "coverage_eps0.2.json")
    assert (old.delta, old.evidence["n_episodes"]) == (0.2, 24)
    assert main([*STOP, "--episodes", "30", "--delta", "0.15", "--out", str(out)]) == 0
    report = (out / "stop_report.md").read_text()
    assert "certified on 30 calibration episodes" in report and "δ = 0.15" in report
    new = load_stop_calibration(out / "stop" / "coverage_eps0.2.json")
    assert (new.delta, new.evidence["n_episodes"]) == (0.15, 30)  # before: the old file
    log = out / "stop" / "coverage.study" / "trials.jsonl"
    assert log.read_bytes().count(b"\n") == 30


# -- team-study: kind check, lock, same-arguments rule, resume --------------------------------

TEAM = ["team-study", "--preset", "quick", "--set", "search.t_max=60", "--robots", "1,2",
        "--sharing", "full", "--planning", "coordinated"]  # fmt: skip


def _one_line(capsys: pytest.CaptureFixture[str], phrase: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error: "), err
    assert phrase in err[0], err[0]


@pytest.fixture(scope="module")
def team_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("team") / "t"
    assert main([*TEAM, "--seeds", "2", "--out", str(out)]) == 0
    return out


def test_team_study_refuses_a_folder_of_another_study_kind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "search"
    argv = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random",
            "--executor", "serial", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    before = _snapshot(out)
    capsys.readouterr()
    assert main([*TEAM, "--seeds", "1", "--out", str(out)]) == 2
    _one_line(capsys, "holds a search study")
    assert _snapshot(out) == before  # before: config.json, trials.csv, summary.csv replaced


def test_a_search_study_refuses_a_team_study_folder(
    team_study: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _snapshot(team_study)
    argv = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random",
            "--executor", "serial", "--no-progress", "--out", str(team_study)]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 2
    _one_line(capsys, "holds a team study")
    assert _snapshot(team_study) == before


def test_team_study_with_other_arguments_is_refused(
    team_study: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _snapshot(team_study)
    for extra in (["--seeds", "3"], ["--seeds", "2", "--set", "sensor.p_detect=0.8"]):
        capsys.readouterr()
        assert main([*TEAM, *extra, "--out", str(team_study)]) == 2
        _one_line(capsys, "different study")
        assert _snapshot(team_study) == before  # before: the rows were replaced


def test_a_second_team_study_into_a_busy_folder_is_refused(
    team_study: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vlmsearch.study.store import study_lock

    before = _snapshot(team_study)
    with study_lock(team_study):  # another run holds the folder
        capsys.readouterr()
        assert main([*TEAM, "--seeds", "2", "--out", str(team_study)]) == 2
        _one_line(capsys, "another vlmsearch run")
    assert _snapshot(team_study) == before


def test_team_study_resumes_after_kill_9(team_study: Path, tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    argv = [sys.executable, "-m", "vlmsearch", *TEAM, "--seeds", "2", "--out", str(out)]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / "trials.jsonl"
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        if log.exists() and log.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the study finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = log.read_bytes().count(b"\n")
    assert 1 <= done < 4
    # the killed run's pool workers die by PR_SET_PDEATHSIG, asynchronously: until the last
    # one has exited it still shares the folder's lock, and a resume is refused (rightly).
    # Wait for them, bounded, as a user would.
    from vlmsearch.study.store import StudyError, study_lock

    deadline = time.monotonic() + 60
    while True:
        try:
            with study_lock(out):
                break
        except StudyError:
            assert time.monotonic() < deadline, "the killed run's workers never exited"
            time.sleep(0.1)
    assert main([*TEAM, "--seeds", "2", "--out", str(out)]) == 0  # resumes, not refused
    assert log.read_bytes().count(b"\n") == 4  # no trial repeated or lost
    for name in ("trials.csv", "summary.csv"):  # the timings are in timing.csv
        assert (out / name).read_text() == (team_study / name).read_text()
    assert "plan_ms_median" in (out / "timing.csv").read_text().splitlines()[0]


# -- a run that fails before its first result leaves nothing behind --------------------------

SEARCH = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random",
          "--executor", "serial", "--no-progress"]  # fmt: skip


@pytest.mark.parametrize("existed", [False, True])
def test_a_study_failing_in_its_first_trial_removes_what_it_created(
    existed: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vlmsearch.errors import ConfigError
    from vlmsearch.study import engine, search_study
    from vlmsearch.study.conditions import parse_conditions

    out = tmp_path / "a" / "s"
    if existed:
        out.mkdir(parents=True)

    def boom(task: object) -> dict:
        raise ConfigError("a setting only the episode can check")

    monkeypatch.setattr(engine, "run_trial", boom)
    conds = parse_conditions("random")
    with pytest.raises(ConfigError):
        search_study.run_search_study(get_preset("quick"), conds, out, trials=1,
                                      executor="serial", progress=False)  # fmt: skip
    if existed:
        assert out.is_dir() and not list(out.iterdir())  # the user's folder, empty again
    else:
        assert not (tmp_path / "a").exists()  # before: config.json and .lock stayed
    monkeypatch.undo()
    res = search_study.run_search_study(get_preset("quick"), conds, out, trials=1,
                                        executor="serial", progress=False, plot=False)  # fmt: skip
    assert not res.resumed and res.n_new == 1  # the corrected rerun is a new study


def test_a_failed_trial_keeps_a_folder_that_has_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vlmsearch.errors import ConfigError
    from vlmsearch.study import engine, search_study
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.trial import TrialTask

    out = tmp_path / "s"
    real = engine.run_trial

    def second_fails(task: TrialTask) -> dict:
        if task.trial == 1:
            raise ConfigError("the second trial fails")
        return real(task)

    monkeypatch.setattr(engine, "run_trial", second_fails)
    with pytest.raises(ConfigError):
        search_study.run_search_study(get_preset("quick"), parse_conditions("random"), out,
                                      trials=2, executor="serial", progress=False)  # fmt: skip
    assert (out / "config.json").exists()  # one trial is logged: the run resumes from it
    assert (out / "trials.jsonl").read_bytes().count(b"\n") == 1


def test_a_corrected_rerun_into_the_same_folder_works(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    bad = ["--set", "search.candidate_count=unknown", "--set", "search.count_prior=poisson:1e308"]
    assert main([*SEARCH, *bad, "--out", str(out)]) == 2
    _one_line(capsys, "prior")
    assert not out.exists()
    assert main([*SEARCH, "--set", "search.candidate_count=unknown", "--out", str(out)]) == 0


def test_a_huge_query_budget_leaves_nothing_behind(tmp_path: Path) -> None:
    """``budget:k=1e30``: refused (a bound on k) or failing in the first episode, the folder
    must not keep a config.json that refuses the corrected rerun."""
    out = tmp_path / "s"
    argv = [*SEARCH, "--conditions", "eig", "--out", str(out)]
    try:
        code = main([*argv, "--set", "search.query_policy=budget:k=1e30"])
    except (ValueError, MemoryError):
        code = None  # no bound on k yet: the first step fails (issue 25 §4 adds the bound)
    assert code != 0
    assert not out.exists()
    assert main([*argv, "--set", "search.query_policy=budget:k=2"]) == 0


def test_a_team_study_of_an_older_version_resumes(team_study: Path, tmp_path: Path) -> None:
    """A folder written before team studies had ``study`` and ``backend`` (and no trial log)
    is the same study: its rerun with the same arguments runs, not refused."""
    out = tmp_path / "old"
    out.mkdir()
    config = json.loads((team_study / "config.json").read_text())
    old = {k: config[k] for k in ("preset", "robots", "sharings", "plannings", "seeds")}
    (out / "config.json").write_text(json.dumps(old))
    assert main([*TEAM, "--seeds", "2", "--out", str(out)]) == 0
    assert (out / "trials.csv").read_text() == (team_study / "trials.csv").read_text()


def test_a_sweep_with_other_calibration_targets_is_another_study(tmp_path: Path) -> None:
    """Its per-cell calibrations are fitted on that many targets: a rerun with another
    number must not reuse them (before: it resumed and kept them)."""
    from vlmsearch.study.store import StudyError
    from vlmsearch.study.sweep import parse_grid, run_sweep

    out = tmp_path / "w"
    args = dict(trials=1, executor="serial", progress=False, plot=False)
    grid, conds = parse_grid(["sensor.p_detect=0.9"]), [parse_condition("random")]
    run_sweep(get_preset("quick"), grid, conds, out, calibration_targets=50, **args)
    with pytest.raises(StudyError, match="calibration_targets"):
        run_sweep(get_preset("quick"), grid, conds, out, calibration_targets=60, **args)


def _hold_lock_with_a_forked_worker(out: str, ready: Any, worker_pid: Any) -> None:
    """In a child process: hold `out`'s study lock and fork a long-lived 'pool worker'."""
    import multiprocessing
    import time

    from vlmsearch.study.store import release_inherited_locks, study_lock

    ctx = multiprocessing.get_context("fork")
    with study_lock(out):
        worker = ctx.Process(target=_worker, args=(release_inherited_locks,), daemon=False)
        worker.start()
        worker_pid.value = worker.pid
        time.sleep(0.5)  # the worker has run its initializer
        ready.set()
        time.sleep(60)  # killed by the test long before


def _worker(initializer: Any) -> None:
    import time

    initializer()
    time.sleep(30)  # an orphan that outlives the run (bounded)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="forked workers only")
def test_a_killed_runs_lock_ends_with_it_not_with_its_workers(tmp_path: Path) -> None:
    """kill -9 of a run frees its folder at once, though a forked worker still lives."""
    import multiprocessing
    import signal
    import time

    from vlmsearch.study.store import study_lock

    ctx = multiprocessing.get_context("fork")
    ready, worker_pid = ctx.Event(), ctx.Value("i", 0)
    out = tmp_path / "study"
    run = ctx.Process(target=_hold_lock_with_a_forked_worker, args=(str(out), ready, worker_pid))
    run.start()
    try:
        assert ready.wait(30)
        os.kill(run.pid, signal.SIGKILL)  # type: ignore[arg-type]
        deadline = time.monotonic() + 10  # not join(): the worker holds its sentinel pipe
        while run.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert run.exitcode == -signal.SIGKILL
        with study_lock(out):  # the orphaned worker is alive and holds no lock
            os.kill(worker_pid.value, 0)  # still running
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(worker_pid.value, signal.SIGKILL)
        if run.is_alive():
            run.kill()
