"""Loaded calibration and observation-model files: every number finite, hostile JSON refused.

NaN passes every comparison (``NaN < 0`` and ``|NaN - 1| > tol`` are both false), so each
array is checked with `isfinite` before its range; a 5000-digit integer or nesting 100 000
deep is a one-line `CalibrationError`, not a ValueError or RecursionError.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.belief.calibration_format import load_calibration, load_observation_model
from vlmsearch.belief.observation_model import SemanticObservationModel, default_observation_model
from vlmsearch.errors import CalibrationError
from vlmsearch.world.attributes import get_vocabulary

VOCAB = get_vocabulary("paper")


def _model() -> dict[str, Any]:
    return default_observation_model(VOCAB).to_dict()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("bin_probs", math.nan),
        ("bin_probs", math.inf),
        ("weights", math.nan),
        ("edges", math.nan),
        ("answers", math.nan),
        ("answers", math.inf),
    ],
)
def test_non_finite_numbers_are_refused(field: str, value: float) -> None:
    data = _model()
    attr = data["attributes"][1]
    if field == "answers":
        attr["answers"][0][0][0][0] = value
    else:
        attr[field][0] = value
    with pytest.raises(CalibrationError, match=field.rstrip("s")):
        SemanticObservationModel.from_dict(data)


def test_the_default_model_still_loads() -> None:
    assert SemanticObservationModel.from_dict(_model()) == default_observation_model(VOCAB)


@pytest.mark.parametrize(
    "text",
    [
        '{"format": "vlmsearch.calibration", "n": ' + "9" * 5000 + "}",
        "[" * 100_000 + "]" * 100_000,
        '{"attributes": [{"name": "color", "values": ["a", "b"], "edges": [1e999999]}]}',
        '{"format_version": 1, "attributes": [{"name": "c", "bin_probs": [' + "9" * 400 + "]}]}",
    ],
)
def test_hostile_json_is_one_calibration_error(tmp_path: Path, text: str) -> None:
    path = tmp_path / "c.json"
    path.write_text(text)
    for load in (
        lambda: load_observation_model(path, "direct-score", "paper"),
        lambda: load_calibration(path),
    ):
        with pytest.raises(CalibrationError) as info:
            load()
        assert "\n" not in str(info.value)


def test_nan_written_literally_is_refused(tmp_path: Path) -> None:
    data = _model()
    data["attributes"][0]["bin_probs"] = [math.nan] * len(data["attributes"][0]["bin_probs"])
    path = tmp_path / "m.json"
    path.write_text(json.dumps(data))
    assert "NaN" in path.read_text()
    with pytest.raises(CalibrationError, match="bin_probs"):
        load_observation_model(path, "direct-score", "paper")
