"""The stop study's trajectory cache: a valid one is reused, a stale one recomputed, a
corrupt one refused (the CLI cases are in tests/test_cli_reliability.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlmsearch.study.stop_calibration import StopCalibrationError
from vlmsearch.study.stop_study import _cached_trajectories

SETTING = {"preset": {"name": "quick"}, "planner": "random"}


def _write(tmp: Path, **fields: object) -> Path:
    data = {
        "setting": SETTING,
        "n": 2,
        "max_pi": [[0.5, 1], [0.25]],
        "correct": [[False, True], [True]],
    }
    path = tmp / "t.json"
    path.write_text(json.dumps({**data, **fields}))
    return path


def test_a_valid_cache_is_read_back(tmp_path: Path) -> None:
    got = _cached_trajectories(_write(tmp_path), SETTING, 2)
    assert got == ([[0.5, 1.0], [0.25]], [[False, True], [True]])


def test_a_stale_or_absent_cache_is_recomputed(tmp_path: Path) -> None:
    assert _cached_trajectories(tmp_path / "none.json", SETTING, 2) is None
    assert _cached_trajectories(_write(tmp_path), SETTING, 3) is None  # another episode count
    assert _cached_trajectories(_write(tmp_path), {"other": 1}, 2) is None
    assert _cached_trajectories(_write(tmp_path, n=True), SETTING, 1) is None  # true is not 1


@pytest.mark.parametrize(
    "fields",
    [
        {"max_pi": None},
        {"max_pi": [[0.5]]},  # one episode of two
        {"max_pi": [[float("nan"), 1], [0.25]]},
        {"max_pi": [[True, 1], [0.25]]},
        {"correct": [[0, 1], [1]]},
        {"correct": "yes"},
    ],
)
def test_a_corrupt_cache_is_refused(tmp_path: Path, fields: dict[str, object]) -> None:
    with pytest.raises(StopCalibrationError, match="delete it to recompute"):
        _cached_trajectories(_write(tmp_path, **fields), SETTING, 2)
