"""`vlmsearch sweep`: grid × conditions on paired seeds, resumable, cells.csv and heatmaps."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from vlmsearch.cli import main
from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.search_study import run_search_study
from vlmsearch.study.store import StudyError
from vlmsearch.study.sweep import grid_cells, parse_grid, run_sweep

QUICK = get_preset("quick").with_overrides(search={"t_max": 60})
CONDS = parse_conditions("random,eig:alpha=0.5:beta=0.5")


def test_grid_parsing_and_cells() -> None:
    axes = parse_grid(["sensor.p_detect=0.6,0.9", "search.horizon=2,3,4"])
    cells = grid_cells(axes)
    assert len(cells) == 6 and cells[0] == (("sensor.p_detect", "0.6"), ("search.horizon", "2"))
    for bad in (
        [],
        ["sensor.p_detect"],
        ["sensor.p_detect=0.6", "sensor.p_detect=0.9"],
        ["sensor.nope=1"],
        ["sensor.p_detect=abc"],
        ["sensor.p_detect=nan"],
        ["sensor.p_detect=0.5,0.5"],
    ):
        with pytest.raises(ConfigError):
            parse_grid(bad)


def test_sweep_cells_match_search_studies_and_resume(tmp_path: Path) -> None:
    axes = parse_grid(["sensor.p_detect=0.6,0.9"])
    out = tmp_path / "sweep"
    res = run_sweep(QUICK, axes, CONDS, out, trials=3, calibrate=False, executor="serial",
                    progress=False, plot=True)  # fmt: skip
    assert res.n_new == 12 and not res.resumed
    cells = pd.read_csv(out / "cells.csv")
    assert len(cells) == 4 and set(cells["sensor.p_detect"]) == {0.6, 0.9}
    for col in ("converged", "correct", "accuracy_among_converged"):
        defined = cells[col].notna()  # accuracy among converged is undefined with none converged
        assert (cells.loc[defined, f"{col}_ci_low"] <= cells.loc[defined, col]).all()
        assert (cells.loc[defined, col] <= cells.loc[defined, f"{col}_ci_high"]).all()
    assert (out / "heatmap_converged.png").stat().st_size > 1000
    # a cell equals the search study run with that override: the same paired seeds
    single = run_search_study(QUICK.with_overrides(sensor={"p_detect": 0.6}), CONDS,
                              tmp_path / "single", trials=3, executor="serial", progress=False,
                              plot=False)  # fmt: skip
    trials = pd.read_csv(out / "trials.csv")
    mine = trials[trials["cell"] == "sensor.p_detect=0.6"].drop(columns="cell")
    pd.testing.assert_frame_equal(
        mine.reset_index(drop=True), pd.read_csv(tmp_path / "single" / "trials.csv")
    )
    assert single.n_new == 6
    again = run_sweep(QUICK, axes, CONDS, out, trials=3, calibrate=False, executor="serial",
                      progress=False, plot=False)  # fmt: skip
    assert again.resumed and again.n_new == 0
    with pytest.raises(StudyError, match="different"):
        run_sweep(QUICK, parse_grid(["sensor.p_detect=0.5"]), CONDS, out, trials=3,
                  calibrate=False, executor="serial", progress=False)  # fmt: skip


def test_sweep_calibrates_each_cell(tmp_path: Path) -> None:
    axes = parse_grid(["world.image_size=48,64"])
    cov = parse_conditions("coverage")
    res = run_sweep(QUICK, axes, cov, tmp_path, trials=1, calibration_targets=60,
                    executor="serial", progress=False, plot=False)  # fmt: skip
    assert res.n_new == 2
    assert (tmp_path / "cells" / "000" / "calibration.json").exists()
    assert (tmp_path / "cells" / "001" / "calibration.json").exists()


@pytest.mark.parametrize(
    "args",
    [
        [],  # no --grid
        ["--grid", "sensor.radius=0,1", "--grid", "sensor.radius=2"],
        ["--grid", "sensor.bogus=1"],
        ["--grid", "sensor.p_detect=nan"],
        ["--grid", "sensor.radius=0,1", "--trials", "5000", "--conditions", "paper"],
        ["--grid", "sensor.radius=1", "--executor", "bogus"],
        ["--grid", "sensor.radius=1", "--conditions", "nope"],
    ],
)
def test_sweep_bad_input_exits_2_and_writes_nothing(
    args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x"
    rc = main(["sweep", "--preset", "quick", "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("vlmsearch: error:")
    assert not out.exists()
