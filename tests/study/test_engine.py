"""The one study engine: every study is a `StudySpec` run by `run_study` over `run_trial`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from vlmsearch.config import Preset, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study import engine
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.engine import StudySpec, run_study
from vlmsearch.study.stats import bootstrap_interval, mcnemar_exact, time_to_resolution
from vlmsearch.study.sweep import parse_grid, run_sweep
from vlmsearch.study.team_study import run_team_study

QUICK = get_preset("quick").with_overrides(search={"t_max": 40})
WALL = ("plan_ms_median", "plan_ms_max", "plan_ms_total", "wall_s", "vlm_wait_s")


def _records(out: Path) -> list[dict]:
    return list(csv.DictReader((out / "trials.csv").open()))


def test_a_sweep_runs_concurrently_and_saves_traces(tmp_path: Path) -> None:
    """The sweep had neither --concurrency nor --save-traces; on the engine it has both."""
    axes = parse_grid(["sensor.p_detect=0.6,0.9"])
    conds = parse_conditions("random")
    kw = {"trials": 2, "calibrate": False, "progress": False, "plot": False}
    serial = run_sweep(QUICK, axes, conds, tmp_path / "a", executor="serial", **kw)
    threads = run_sweep(QUICK, axes, conds, tmp_path / "b", concurrency=2, save_traces=True, **kw)
    assert serial.n_new == threads.n_new == 4
    assert (tmp_path / "a" / "trials.csv").read_text() == (
        tmp_path / "b" / "trials.csv"
    ).read_text()
    for g in ("000", "001"):
        traces = sorted((tmp_path / "b" / "cells" / g / "traces").glob("*.jsonl"))
        assert [t.name for t in traces] == ["random_trial000.jsonl", "random_trial001.jsonl"]
    assert not (tmp_path / "a" / "cells").exists()


def test_the_team_study_runs_the_planner_of_its_condition(tmp_path: Path) -> None:
    """The planner was hard-coded to "eig"; now it is the condition's (default eig)."""
    kw = {"robots": (2,), "sharings": ("full",), "plannings": ("coordinated",), "seeds": (0,)}
    run_team_study(QUICK, tmp_path / "eig", **kw)
    run_team_study(QUICK, tmp_path / "rnd", conditions="random", **kw)
    config = json.loads((tmp_path / "rnd" / "config.json").read_text())
    assert [c["planner"] for c in config["conditions"]] == ["random"]
    eig, rnd = _records(tmp_path / "eig")[0], _records(tmp_path / "rnd")[0]
    assert list(eig) == list(rnd)  # one planner: today's columns, no condition column
    assert (eig["steps"], eig["vlm_queries"]) != (rnd["steps"], rnd["vlm_queries"])
    log = [json.loads(line) for line in (tmp_path / "rnd" / "trials.jsonl").open()]
    assert [r["condition"] for r in log] == ["random"]
    # the wall clock is in timing.csv, keyed as trials.csv is
    timing = list(csv.DictReader((tmp_path / "rnd" / "timing.csv").open()))
    assert float(timing[0]["plan_ms_median"]) >= 0 and timing[0]["seed"] == "0"


def test_a_team_study_of_two_planners_keeps_them_apart(tmp_path: Path) -> None:
    kw = {"robots": (1, 2), "sharings": ("full",), "plannings": ("coordinated",), "seeds": (0,)}
    summary = run_team_study(QUICK, tmp_path, conditions="random,coverage", **kw)
    rows = _records(tmp_path)
    assert [(r["robots"], r["condition"]) for r in rows] == [
        ("1", "random"), ("1", "coverage"), ("2", "random"), ("2", "coverage"),
    ]  # fmt: skip
    assert [(r["robots"], r["condition"]) for r in summary] == [
        (1, "random"), (1, "coverage"), (2, "random"), (2, "coverage"),
    ]  # fmt: skip


def test_every_study_runs_through_run_trial(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No private loop: the team study runs its trials through `engine.run_trial` too."""
    seen: list[tuple[str, int]] = []
    real = engine.run_trial

    def spy(task: engine.TrialTask) -> dict:
        seen.append((task.condition.key, Preset.from_dict(task.preset).team.robots))
        return real(task)

    monkeypatch.setattr(engine, "run_trial", spy)
    kw = {"robots": (1, 2), "sharings": ("full",), "plannings": ("coordinated",), "seeds": (0,)}
    run_team_study(QUICK, tmp_path / "team", executor="serial", **kw)
    assert seen == [("eig-0.5-0.5", 1), ("eig-0.5-0.5", 2)]  # "eig": params as before, {}


def test_a_spec_with_explicit_seeds_runs_them_in_order(tmp_path: Path) -> None:
    spec = StudySpec(kind="search", preset=QUICK, conditions=tuple(parse_conditions("random")),
                     seeds=(5, 2), record={"seeds": [5, 2]})  # fmt: skip
    run = run_study(spec, tmp_path, lambda _out, recs: len(recs), executor="serial",
                    progress=False)  # fmt: skip
    assert run.tables == 2 and [(r["trial"], r["seed"]) for r in run.records] == [(0, 5), (1, 2)]
    again = run_study(spec, tmp_path, lambda _out, recs: len(recs), executor="serial",
                      progress=False)  # fmt: skip
    assert again.resumed and again.n_new == 0


def test_one_statistics_module() -> None:
    # McNemar: exactly 1 when the discordant counts differ by at most one (the doubled
    # binomial tail gave 1 - 2**-52 there, and the baseline study's copy gave 1.0)
    a = np.array([True] * 17 + [False] * 18)
    assert mcnemar_exact(a, ~a).p == 1.0
    assert mcnemar_exact([True, True, True], [False, False, False]).p == pytest.approx(0.25)
    # non-converged trials count at T_max
    assert time_to_resolution([3, 7], [True, False], 40).tolist() == [3.0, 40.0]
    # too few values: NaN without drawing (the team study's intervals stay as they were)
    rng = np.random.default_rng(0)
    assert np.isnan(bootstrap_interval([1.0], rng, lambda x: x.mean(axis=1), min_n=2)).all()
    assert rng.integers(0, 10**9) == np.random.default_rng(0).integers(0, 10**9)


def test_cells_with_their_own_conditions_and_trials(tmp_path: Path) -> None:
    """The baseline groups and the stop study's rules: cells that are not a full grid."""
    conds = tuple(parse_conditions("random,coverage"))
    spec = StudySpec(kind="baselines", preset=QUICK, conditions=conds, cells=((), ()),
                     names=("a", "b"), cell_conditions=(("random",), None),
                     cell_trials=(None, 1), trials=2)  # fmt: skip
    run = run_study(spec, tmp_path, lambda _out, recs: None, executor="serial", progress=False)
    assert [(r["cell"], r["condition"], r["trial"]) for r in run.records] == [
        ("a", "random", 0), ("a", "random", 1), ("b", "random", 0), ("b", "coverage", 0),
    ]  # fmt: skip
    same = StudySpec(kind="baselines", preset=QUICK, conditions=conds, cells=((), ()),
                     names=("a", "a"))  # fmt: skip
    with pytest.raises(ConfigError, match="two cells of one name"):
        run_study(same, tmp_path / "x", lambda _out, recs: None, executor="serial")
    assert not (tmp_path / "x").exists()


def test_a_query_study_is_one_resumable_study(tmp_path: Path) -> None:
    from vlmsearch.study.query_study import run_query_study

    kw = {"trials": 1, "policies": ("every", "budget:k=1"), "conditions": ("random",),
          "executor": "serial", "progress": False, "plot": False}  # fmt: skip
    first = run_query_study(QUICK, tmp_path, **kw)
    assert json.loads((tmp_path / "config.json").read_text())["study"] == "query"
    assert (tmp_path / "trials.jsonl").read_bytes().count(b"\n") == 2
    for key in ("every", "budget-k=1"):  # each policy's search-study tables, as before
        assert (tmp_path / "policies" / key / "summary.csv").exists()
    again = run_query_study(QUICK, tmp_path, **kw)
    assert (tmp_path / "trials.jsonl").read_bytes().count(b"\n") == 2  # nothing rerun
    assert again.trials.drop(columns=list(WALL)).equals(first.trials.drop(columns=list(WALL)))


def test_a_team_study_saves_one_trace_per_trial(tmp_path: Path) -> None:
    """--save-traces for every study: the team study had none; its traces are the one format."""
    from vlmsearch.records import read_trace

    kw = {"robots": (2,), "sharings": ("full",), "plannings": ("coordinated",), "seeds": (0,)}
    run_team_study(QUICK, tmp_path, save_traces=True, executor="serial", **kw)
    (trace,) = (tmp_path / "cells" / "000" / "traces").glob("*.jsonl")
    assert trace.name == "eig-0.5-0.5_trial000.jsonl"
    read = read_trace(trace)  # validated: header, then steps 0..T
    assert read.header.preset["team"]["robots"] == 2 and read.steps
