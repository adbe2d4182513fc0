"""The preset fit: objective, grid, and a tiny end-to-end run of fit.csv."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from vlmsearch.config import apply_overrides, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.fit import (
    FIT_FIXED,
    FIT_GRID,
    FIT_QUERY_GRID,
    FIT_QUERY_TARGET,
    choose_query_policy,
    fit_objective,
    run_fit,
)
from vlmsearch.study.stop_study import run_stop_study
from vlmsearch.study.sweep import parse_grid


def test_objective() -> None:
    assert fit_objective(20.0, 72.7, 91.0) == 0.0
    assert fit_objective(30.0, 72.7, 91.0) == 100.0
    assert fit_objective(20.0, 62.7, 95.0) == 100.0 + 4.0
    assert fit_objective(20.0, 72.7, 88.0) == 1.0


def test_fit_grid_is_valid_and_has_at_most_three_free_parameters() -> None:
    axes = parse_grid(list(FIT_GRID))
    assert len(axes) <= 3
    apply_overrides(get_preset("wide-view"), list(FIT_FIXED))


def test_query_grid_is_one_parameter_of_valid_policies() -> None:
    (axis,) = parse_grid([FIT_QUERY_GRID])
    assert axis.key == "search.query_policy" and axis.values[0] == "every"
    assert FIT_QUERY_TARGET == 16.2  # the paper's Spatial-EIG queries per trial (§V-B)


def test_choose_query_policy_takes_the_closest_count_and_the_earlier_on_ties() -> None:
    assert choose_query_policy([("every", 27.0), ("a", 15.7), ("b", 14.0)]) == "a"
    assert choose_query_policy([("every", 17.2), ("a", 15.2)]) == "every"  # 1.0 each
    assert choose_query_policy([("every", 10.0), ("a", 30.0)], target=21.0) == "a"
    with pytest.raises(ValueError):
        choose_query_policy([])


def test_run_fit_ranks_cells_and_fits_the_query_policy_on_spatial_eig_only(
    tmp_path: Path,
) -> None:
    base = get_preset("quick").with_overrides(search={"t_max": 60})
    qgrid = "search.query_policy=every,decisive:tau=0.001"
    table = run_fit(tmp_path, base=base, grid=["sensor.p_detect=0.5,0.9"], query_grid=qgrid,
                    trials=2, interface_targets=50, progress=False)  # fmt: skip
    assert list(table["objective_pp2"]) == sorted(table["objective_pp2"])
    on_disk = pd.read_csv(tmp_path / "fit.csv")
    assert len(on_disk) == 2 and {"random_converged_pp", "interface_accuracy_pp"} <= set(on_disk)
    queries = pd.read_csv(tmp_path / "queries.csv")
    assert len(queries) == 4  # every cell x policy, Spatial-EIG's counts
    cells = pd.read_csv(tmp_path / "sweep" / "cells.csv")
    assert set(cells["condition"]) == {"eig-1-0", "random", "coverage"}
    for _, row in on_disk.iterrows():
        mine = queries[queries["cell"] == row["cell"]]
        counts = list(zip(mine["query_policy"], mine["spatial_eig_queries"], strict=True))
        assert row["query_policy"] == choose_query_policy(counts)
        # the baselines are read under the chosen policy
        key = f"{row['cell']};search.query_policy={row['query_policy']}"
        rnd = cells[(cells["cell"] == key) & (cells["condition"] == "random")]
        assert 100 * float(rnd["converged"].iloc[0]) == row["random_converged_pp"]


def test_run_fit_without_a_query_grid_runs_the_baselines_only(tmp_path: Path) -> None:
    base = get_preset("quick").with_overrides(search={"t_max": 40})
    table = run_fit(tmp_path, base=base, grid=["sensor.p_detect=0.9"], query_grid=None,
                    trials=1, interface_targets=50, progress=False)  # fmt: skip
    assert "query_policy" not in table and not (tmp_path / "queries.csv").exists()
    cells = pd.read_csv(tmp_path / "sweep" / "cells.csv")
    assert set(cells["condition"]) == {"random", "coverage"}


def test_run_fit_refuses_a_query_grid_over_another_field(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"search\.query_policy only"):
        run_fit(tmp_path, base=get_preset("quick"), grid=["sensor.p_detect=0.9"],
                query_grid="sensor.radius=0,1", trials=1, progress=False)  # fmt: skip
    with pytest.raises(ConfigError, match="decisive"):
        run_fit(tmp_path, base=get_preset("quick"), grid=["sensor.p_detect=0.9"],
                query_grid="search.query_policy=every,decisive:tau=-1", trials=1,
                progress=False)  # fmt: skip


def test_stop_study_writes_its_table(tmp_path: Path) -> None:
    base = get_preset("quick").with_overrides(search={"t_max": 60})
    table = run_stop_study(base, parse_conditions("coverage"), tmp_path, trials=2, episodes=30,
                           eps_values=(0.2, 0.001), delta=0.2, progress=False)  # fmt: skip
    assert list(table["rule"]) == ["threshold:0.95", "risk:0.2", "risk:0.001"]
    assert pd.isna(table["stop"].iloc[2])  # far too few episodes for eps = 0.001
    text = (tmp_path / "stop_report.md").read_text()
    assert "not certified" in text and "risk:0.2" in text


def test_run_fit_passes_executor_concurrency_and_traces_to_its_sweep(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: dict[str, object] = {}

    def spy(*args: object, **kwargs: object) -> None:
        seen.update(kwargs)
        raise KeyboardInterrupt  # stop before the interface studies

    monkeypatch.setattr("vlmsearch.study.fit.run_sweep", spy)
    with pytest.raises(KeyboardInterrupt):
        run_fit(tmp_path, base=get_preset("quick"), trials=1, executor="serial",
                concurrency=3, save_traces=True)  # fmt: skip
    assert (seen["executor"], seen["concurrency"], seen["save_traces"]) == ("serial", 3, True)


def test_run_fit_passes_yes_to_its_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A fit past the sweep's confirmation size (--trials 50: 10 800 trials) runs with --yes."""
    seen: dict[str, object] = {}

    def spy(*args: object, **kwargs: object) -> None:
        seen.update(kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr("vlmsearch.study.fit.run_sweep", spy)
    with pytest.raises(KeyboardInterrupt):
        run_fit(tmp_path, base=get_preset("quick"), trials=50, yes=True)
    assert seen["yes"] is True
    with pytest.raises(ConfigError, match="--yes"):
        from vlmsearch.study.sweep import check_sweep_size

        axes = parse_grid([*FIT_GRID, FIT_QUERY_GRID])
        check_sweep_size(axes, 3, 50, True, False)  # what the fit's sweep refuses without it
