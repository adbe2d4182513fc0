"""The calibration file format: a fitted `Calibration`, its versioned JSON, and the loaders.

`load_calibration` reads a calibration file; `load_observation_model` reads either a
calibration file or a bare `SemanticObservationModel` file (what `episode`/`search` take).
Fitting lives in `vlmsearch.belief.calibration`; running a calibration study (querying a
VLM) in `vlmsearch.study.calibration_study`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.errors import CalibrationError
from vlmsearch.util import JSON_ERRORS, atomic_write_json, read_json_file, read_user_text
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "CALIBRATION_FORMAT",
    "FORMAT_VERSION",
    "BinReport",
    "Calibration",
    "load_calibration",
    "load_observation_model",
]

CALIBRATION_FORMAT = "vlmsearch.calibration"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class BinReport:
    """Fit diagnostics of one (attribute, quality bin)."""

    bin: int
    lo: float
    hi: float
    weight: float
    n_fit: int
    n_holdout: int
    accuracy: float
    nll_fit_before: float
    nll_fit_after: float
    nll_holdout_before: float
    nll_holdout_after: float


def _nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _none_to_nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


def _bin_report(row: Mapping[str, Any]) -> BinReport:
    """A `BinReport` from its JSON object (None for a float that was NaN or infinite)."""
    counts = ("bin", "n_fit", "n_holdout")
    fields: dict[str, Any] = {k: v if k in counts else _none_to_nan(v) for k, v in row.items()}
    return BinReport(**fields)


@dataclass(frozen=True, eq=False)
class Calibration:
    """A fitted calibration: the observation model, fit diagnostics and provenance.

    `reliability` is the ``(attribute, quality) -> w`` callable `SemanticBelief` takes;
    `observation_model` is what the planner's semantic EIG marginalizes over.
    """

    observation_model: SemanticObservationModel
    vocabulary: Vocabulary
    interface: str
    reports: Mapping[str, tuple[BinReport, ...]]
    #: held-out NLL per attribute and pooled ("all"): {"before": ..., "after": ..., "n": ...}
    holdout_nll: Mapping[str, Mapping[str, float]]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    @property
    def reliability(self) -> Callable[[str, float], float]:
        return self.observation_model.weight

    def weight(self, attribute: str, quality: float) -> float:
        return self.observation_model.weight(attribute, quality)

    def weights(self) -> dict[str, tuple[float, ...]]:
        """Fitted w per attribute, one per quality bin (lowest quality first)."""
        return {
            a.name: tuple(float(w) for w in a.weights) for a in self.observation_model.attributes
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": CALIBRATION_FORMAT,
            "format_version": FORMAT_VERSION,
            **{k: v for k, v in self.metadata.items() if k not in ("format", "format_version")},
            "vocabulary": self.vocabulary.to_dict(),
            "interface": self.interface,
            "bins": {
                a: [
                    {k: _nan_to_none(v) if isinstance(v, float) else v for k, v in vars(r).items()}
                    for r in reps
                ]
                for a, reps in self.reports.items()
            },
            "holdout_nll": {
                a: {k: _nan_to_none(v) if isinstance(v, float) else v for k, v in d.items()}
                for a, d in self.holdout_nll.items()
            },
            "observation_model": self.observation_model.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        if not isinstance(data, Mapping) or data.get("format") != CALIBRATION_FORMAT:
            raise CalibrationError("not a vlmsearch calibration file (no 'format' marker)")
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise CalibrationError(
                f"calibration format version {version!r} is not supported "
                f"(this vlmsearch reads version {FORMAT_VERSION}); recalibrate"
            )
        try:
            vocab = Vocabulary.from_dict(data["vocabulary"])
            model = SemanticObservationModel.from_dict(data["observation_model"])
            reports = {
                str(a): tuple(_bin_report(r) for r in reps) for a, reps in data["bins"].items()
            }
            holdout = {
                str(a): {k: _none_to_nan(v) for k, v in d.items()}
                for a, d in data["holdout_nll"].items()
            }
            interface = str(data["interface"])
        except CalibrationError:
            raise
        except (
            KeyError,
            TypeError,
            ValueError,
            AttributeError,
            AssertionError,
            OverflowError,
            RecursionError,
        ) as exc:
            raise CalibrationError(
                f"corrupt calibration data ({type(exc).__name__}: {exc})"
            ) from None
        model.check_vocabulary(vocab)
        meta_keys = set(data) - {
            "format",
            "format_version",
            "vocabulary",
            "interface",
            "bins",
            "holdout_nll",
            "observation_model",
        }
        return cls(model, vocab, interface, reports, holdout, {k: data[k] for k in meta_keys})

    def save(self, path: Path | str) -> None:
        """Write the calibration as JSON, atomically."""
        atomic_write_json(Path(path), self.to_dict())


def load_calibration(
    path: Path | str,
    vocabulary: Vocabulary | str | None = None,
    interface: str | None = None,
) -> Calibration:
    """Read a calibration file; `CalibrationError` (one line) if it cannot be used.

    Raised for a missing or unreadable file, invalid JSON, a file that is not a calibration,
    another format version, or — when given — another vocabulary (any family or value set
    differs) or another elicitation interface than the one asked for.
    """
    p = Path(path)
    text = read_user_text(p, "calibration file", CalibrationError)
    try:
        data = json.loads(text)
    except JSON_ERRORS as exc:  # bad syntax, a 5000-digit number, nesting 100 000 deep
        why = getattr(exc, "msg", None) or type(exc).__name__
        raise CalibrationError(f"calibration file {p} is not valid JSON ({why})") from None
    try:
        cal = Calibration.from_dict(data)
    except CalibrationError as exc:
        raise CalibrationError(f"{p}: {exc}") from None
    if vocabulary is not None:
        vocab = get_vocabulary(vocabulary) if isinstance(vocabulary, str) else vocabulary
        if vocab.to_dict()["families"] != cal.vocabulary.to_dict()["families"]:
            raise CalibrationError(
                f"{p} was calibrated for vocabulary {cal.vocabulary.name!r} "
                f"({cal.vocabulary.describe()}), not {vocab.name!r} ({vocab.describe()})"
            )
    if interface is not None and interface != cal.interface:
        raise CalibrationError(
            f"{p} was calibrated for interface {cal.interface!r}, not {interface!r}"
        )
    return cal


def load_observation_model(
    path: Path | str, interface: str, vocabulary: Vocabulary | str
) -> SemanticObservationModel:
    """A `SemanticObservationModel` from a calibration file or a bare observation-model file.

    A calibration file is checked against `vocabulary` and `interface` (`load_calibration`);
    every problem raises `CalibrationError` (one line).
    """
    p = Path(path)
    data = read_json_file(p, "calibration file", CalibrationError)
    if isinstance(data, dict) and data.get("format") == CALIBRATION_FORMAT:
        return load_calibration(p, vocabulary=vocabulary, interface=interface).observation_model
    return SemanticObservationModel.from_dict(data)
