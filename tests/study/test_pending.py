"""Pending trials are built on access, not listed up front (issue 25: ``--trials 100000000``
grew memory ~22 MB/s before the first trial)."""

from __future__ import annotations

import dataclasses
import pickle
import random
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.config import get_preset
from vlmsearch.study import engine, search_study, sweep
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.pending import PendingTrials
from vlmsearch.study.trial import TrialTask

CONDS = parse_conditions("random,coverage,greedy")


def _template(seed: int = 0) -> TrialTask:
    return TrialTask(
        preset={"name": "t"},
        condition=CONDS[0],
        trial=0,
        seed=seed,
        interface="direct-score",
        backend=BackendSpec(),
    )


def _eager(
    templates: list[TrialTask], n: int, seed: int, done: set[tuple[int, str, int]]
) -> list[TrialTask]:
    """The list the studies built before (cell, then trial, then condition; done skipped)."""
    return [
        dataclasses.replace(t, condition=c, trial=i, seed=seed + i)
        for g, t in enumerate(templates)
        for i in range(n)
        for c in CONDS
        if (g, c.key, i) not in done
    ]


@pytest.mark.parametrize("n_done", [0, 1, 7, 23])
def test_same_tasks_in_the_same_order_as_the_list(n_done: int) -> None:
    rng = random.Random(n_done)
    templates = [_template(), dataclasses.replace(_template(), interface="label-only")]
    grid = [(g, c.key, i) for g in range(2) for i in range(5) for c in CONDS]
    done = set(rng.sample(grid, n_done))
    noise = [(0, "nope", 1), (5, "random", 0), (0, "random", 99)]  # not in this study
    pending = PendingTrials(templates, CONDS, 5, 10, [*done, *noise])
    want = _eager(templates, 5, 10, done)
    assert len(pending) == len(want)
    assert list(pending) == want  # iteration
    assert [pending[k] for k in range(len(pending))] == want  # indexing
    assert pending[-1] == want[-1] and pending[1:4] == want[1:4]
    cells = [0 if t.interface == "direct-score" else 1 for t in want]
    assert [pending.cell(k) for k in range(len(pending))] == cells
    with pytest.raises(IndexError):
        pending[len(want)]


def test_a_billion_trials_cost_nothing_until_run() -> None:
    pending = PendingTrials([_template()], CONDS, 10**12, 0, [(0, "random", 0)])
    assert len(pending) == 3 * 10**12 - 1
    assert pending[0].condition.key == "coverage" and pending[0].trial == 0
    assert pending[-1].trial == 10**12 - 1
    assert len(pickle.dumps(pending)) < 10_000  # what a worker process is sent


def test_search_study_hands_the_executor_a_lazy_sequence(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: dict[str, Any] = {}

    def capture(ex: Any, tasks: Any, *args: Any, **kwargs: Any) -> int:
        seen["tasks"] = tasks
        return 0

    monkeypatch.setattr(engine, "run_trial_tasks", capture)
    search_study.run_search_study(
        get_preset("quick"),
        CONDS,
        tmp_path / "s",
        trials=1000,  # small: a regression to a list must fail fast, not fill memory
        executor="serial",
        progress=False,
        plot=False,
    )
    tasks = seen["tasks"]
    assert not isinstance(tasks, list) and len(tasks) == 3 * 1000
    assert (tasks[0].trial, tasks[0].condition.key, tasks[0].seed) == (0, "random", 0)


def test_sweep_hands_the_executor_a_lazy_sequence(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: dict[str, Any] = {}

    def capture(ex: Any, tasks: Any, *args: Any, **kwargs: Any) -> int:
        seen["tasks"], seen["record"] = tasks, args[-1]
        return 0

    monkeypatch.setattr(engine, "run_trial_tasks", capture)
    axes = sweep.parse_grid(["sensor.p_detect=0.5,0.9"])
    sweep.run_sweep(
        get_preset("quick"),
        axes,
        CONDS[:1],
        tmp_path / "sw",
        trials=1000,
        calibrate=False,
        executor="serial",
        yes=True,
        progress=False,
        plot=False,
    )
    tasks = seen["tasks"]
    assert not isinstance(tasks, list) and len(tasks) == 2 * 1000
    last = tasks[-1]
    assert last.trial == 999 and last.preset["sensor"]["p_detect"] == 0.9
    assert seen["record"](len(tasks) - 1, {})["cell"] == "sensor.p_detect=0.9"


def test_ray_keeps_two_tasks_per_cpu_in_flight(monkeypatch: pytest.MonkeyPatch) -> None:
    """Submitting every task at once held all of them in Ray before the first finished."""
    import sys
    import types

    from vlmsearch.study.executors import RayExecutor

    state = {"in_flight": 0, "most": 0}

    class Ref:
        def __init__(self, value: Any) -> None:
            self.value = value
            state["in_flight"] += 1
            state["most"] = max(state["most"], state["in_flight"])

    def get(ref: Ref) -> Any:
        state["in_flight"] -= 1
        return ref.value

    fake = types.SimpleNamespace(
        is_initialized=lambda: True,
        cluster_resources=lambda: {"CPU": 3.0},
        remote=lambda fn: types.SimpleNamespace(remote=lambda t: Ref(fn(t))),
        wait=lambda refs, num_returns=1: (refs[:1], refs[1:]),
        get=get,
    )
    monkeypatch.setitem(sys.modules, "ray", fake)
    tasks = PendingTrials([_template()], CONDS, 10**4, 0)  # small: a regression fails fast
    ex = RayExecutor.__new__(RayExecutor)  # no address probe, no real Ray
    ex.workers, ex.address = None, None
    run = ex.run(lambda t: t.trial, tasks)
    got = [next(run) for _ in range(50)]
    run.close()
    assert [trial for _, trial in got] == [k // 3 for k in range(50)]
    assert state["most"] == 6  # 2 x 3 CPUs, not all 3 x 10^4
