"""A 3D study on the process pool: the workers render although this process holds the 3D
engine's GL context (a forked child of such a process hangs at its first render, so the
pools switch to forkserver: `executors.pool_context`)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

from vlmsearch.config import apply_overrides, get_preset
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.executors import pool_context
from vlmsearch.study.search_study import run_search_study


def test_the_pools_fork_from_a_clean_server_once_gl_is_loaded(engine: ModuleType) -> None:
    assert pool_context().get_start_method() == "forkserver"


@pytest.mark.timeout(240)
def test_a_3d_study_runs_on_two_worker_processes(engine: ModuleType, tmp_path: Path) -> None:
    preset = apply_overrides(
        get_preset("quick"),
        ["world.engine=miniworld", "world.vocabulary=3d", "search.t_max=30"],
    )
    run_search_study(preset, parse_conditions("random,coverage"), tmp_path, trials=2,
                     executor="local", workers=2, progress=False, plot=False)  # fmt: skip
    trials = pd.read_csv(tmp_path / "trials.csv")
    assert len(trials) == 4 and (trials["steps"] > 0).all()
    serial = tmp_path / "serial"
    run_search_study(preset, parse_conditions("random,coverage"), serial, trials=2,
                     executor="serial", progress=False, plot=False)  # fmt: skip
    # the same trials in the pool as in this process
    assert (serial / "trials.csv").read_text() == (tmp_path / "trials.csv").read_text()
