"""`sweep --grid`: what a sweep may vary, how its values are read, and its size counted
before anything is built (issue 25, §4; the CLI cases are in tests/test_cli_reliability.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study import sweep as sweep_module
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.engine import cell_preset
from vlmsearch.study.sweep import (
    MAX_CALIBRATIONS_WITHOUT_CONFIRMATION,
    GridAxis,
    check_sweep_size,
    count_cells,
    grid_cells,
    parse_grid,
    run_sweep,
)

QUICK = get_preset("quick").with_overrides(search={"t_max": 60})
RANDOM = parse_conditions("random")


@pytest.mark.parametrize(
    "item", ["world.start=2:3,5:5", "world.start=(2,3),(5,5)", "world.start=( 2 , 3 ),5:5"]
)
def test_pair_valued_keys_are_sweepable(item: str) -> None:
    (axis,) = parse_grid([item])
    assert axis == GridAxis("world.start", ("(2,3)", "(5,5)"))
    starts = [cell_preset(QUICK, c).world.start for c in grid_cells([axis])]
    assert starts == [(2, 3), (5, 5)]
    (rng,) = parse_grid(["world.n_candidates_range=2:4,none"])
    got = [cell_preset(QUICK, c).world.n_candidates_range for c in grid_cells([rng])]
    assert got == [(2, 4), None]


def test_parentheses_protect_the_commas_of_one_value() -> None:
    (axis,) = parse_grid(["search.count_prior=(uniform:1,20),poisson:10"])
    assert axis.values == ("uniform:1,20", "poisson:10")
    base = QUICK.with_overrides(search={"candidate_count": "unknown"})
    priors = [cell_preset(base, c).search.count_prior for c in grid_cells([axis])]
    assert priors == ["uniform:1,20", "poisson:10"]


def test_a_pair_sweep_runs(tmp_path: Path) -> None:
    axes = parse_grid(["world.start=0:0,11:11"])
    res = run_sweep(QUICK, axes, RANDOM, tmp_path / "s", trials=1, calibrate=False,
                    executor="serial", progress=False, plot=False)  # fmt: skip
    assert list(res.cells["cell"]) == ["world.start=(0,0)", "world.start=(11,11)"]


@pytest.mark.parametrize(
    ("item", "fragment"),
    [
        ("trials=1,2", "--trials sets the trials per cell"),  # was accepted and did nothing
        ("team.robots=1,2", "not a field a sweep can vary"),
        ("nope.x=1", "not a field a sweep can vary"),
        ("sensor.nope=1", "valid keys: sensor.radius"),
        ("sensor.p_detect=0.4,0.40", "'0.40' and '0.4' are one value"),  # were two cells
        ("sensor.radius=1,01", "are one value"),
        ("sensor.p_detect=0.5,0.5", "is repeated"),
        ("world.start=2,3", "'2' is not a pair"),
        ("world.start=2:3,(5,x)", "is not a pair"),
        ("sensor.p_detect=abc", "--grid sensor.p_detect=abc"),
    ],
)
def test_bad_grid_items_are_one_line_errors(item: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_grid([item])
    assert fragment in str(err.value) and "\n" not in str(err.value)


def _axes(n_axes: int, n_values: int) -> list[GridAxis]:
    keys = ["world.width", "world.height", "search.horizon", "sensor.radius", "world.image_size"]
    return [GridAxis(k, tuple(str(16 + v) for v in range(n_values))) for k in keys[:n_axes]]


def test_the_size_is_counted_before_any_cell_is_built(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def never(*_: object) -> None:
        raise AssertionError("cells built before the size check")

    monkeypatch.setattr(sweep_module, "grid_cells", never)
    axes = _axes(5, 50)
    assert count_cells(axes) == 50**5
    for yes in (False, True):  # 312 M cells: refused even with --yes
        with pytest.raises(ConfigError, match="312500000 grid cells; at most"):
            run_sweep(QUICK, axes, RANDOM, tmp_path / "s", trials=1, yes=yes, progress=False)
    with pytest.raises(ConfigError, match="at most 1000000 are allowed"):
        run_sweep(QUICK, _axes(2, 100), RANDOM, tmp_path / "s", trials=101, yes=True,
                  calibrate=False, progress=False)  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_the_confirmation_counts_the_calibrations() -> None:
    axes = _axes(4, 10)  # 10 000 cells x 1 condition x 1 trial: 10 000 calibrations
    with pytest.raises(ConfigError, match=r"10000 per-cell calibrations.*--yes"):
        check_sweep_size(axes, 1, 1, calibrate=True, yes=False)
    assert check_sweep_size(axes, 1, 1, calibrate=True, yes=True) == (10_000, 10_000)
    assert check_sweep_size(axes, 1, 1, calibrate=False, yes=False) == (10_000, 0)
    few = _axes(1, MAX_CALIBRATIONS_WITHOUT_CONFIRMATION)
    assert check_sweep_size(few, 1, 1, calibrate=True, yes=False)[1] == 100
    with pytest.raises(ConfigError, match="--yes"):
        check_sweep_size(_axes(1, 101), 1, 1, calibrate=True, yes=False)
