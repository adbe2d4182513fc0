"""Semantic observation model: what a VLM answer looks like, given the truth and the image quality.

The planner's semantic EIG (eq. 14, 17) marginalizes future VLM outcomes under this model,
and the semantic belief takes its reliability weights w_t^a (eq. 7) from it, so both use
one description of the VLM. Per attribute a it holds

* quality bins: interior edges e_1 < … < e_{B−1} in the units of
  `vlmsearch.vlm.quality.image_quality` (higher = sharper). Bin b holds qualities q with
  e_b <= q < e_{b+1} (e_0 = −∞, e_B = +∞), i.e. ``np.searchsorted(edges, q, side="right")``;
* ``bin_probs`` (B,): the probability that a future view falls in each bin;
* ``weights`` (B,): the reliability weight w ∈ [0, 1] of an answer from each bin;
* ``answers`` (B, K, S, K): S representative answer distributions q for each (bin, true
  value) — the empirical answer distribution the planner samples from.

The planner couples the attributes of one view through a common quality quantile (one image
has one sharpness), and samples answers independently per attribute given the bin.

`default_observation_model` is a documented parametric stand-in used when no calibration is
given; `belief.calibration` fits the same dataclass from real VLM answers. Both serialize
through `to_dict` / `from_dict` (plain JSON types, versioned).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlmsearch.errors import CalibrationError
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "DEFAULT_ACCURACY",
    "DEFAULT_CONCENTRATION",
    "DEFAULT_QUALITY_EDGES",
    "MODEL_FORMAT_VERSION",
    "AttributeObservationModel",
    "SemanticObservationModel",
    "default_observation_model",
]

MODEL_FORMAT_VERSION = 1

FloatArray = NDArray[np.float64]

#: Interior quality-bin edges of the default model, in `image_quality` units. They are the
#: image-quality values of paper-preset candidate views degraded at blur 0.25, 0.5 and 0.75
#: (medians over rendered views), so under the paper's Uniform[0, 1] blur the four bins are
#: about equally likely; `tests/planning/test_observation_model.py` re-derives them.
DEFAULT_QUALITY_EDGES: tuple[float, ...] = (0.24, 0.47, 0.70)

#: Expected probability the default model's answer puts on the true value, per attribute
#: family and quality bin (blurriest bin first). Blur hurts texture first, then shape, colour
#: last (DESIGN §5); families not listed use the "default" row. Size and outline are the
#: embedded VLM's measured mean probability on the true value per bin (`docs/families`:
#: the blur levels bounding each bin averaged), capped at the colour row's 0.97: size,
#: read from the object's area through the shape posterior, suffers when shape does; the
#: rim's coverage excess survives blur nearly intact.
DEFAULT_ACCURACY: dict[str, tuple[float, ...]] = {
    "color": (0.85, 0.92, 0.95, 0.97),
    "shape": (0.45, 0.70, 0.88, 0.95),
    "pattern": (0.38, 0.50, 0.80, 0.93),
    "size": (0.84, 0.90, 0.92, 0.93),
    "outline": (0.97, 0.97, 0.97, 0.97),
    "default": (0.50, 0.70, 0.85, 0.93),
}

#: Dirichlet concentration κ of the default answers: q ~ Dir(κ·K·m) with mean m, so larger
#: κ means answers closer to their mean.
DEFAULT_CONCENTRATION: float = 2.0


def _ro(a: ArrayLike, dtype: type = np.float64) -> NDArray[Any]:
    arr: NDArray[Any] = np.array(a, dtype=dtype)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class AttributeObservationModel:
    """The observation model of one attribute (see the module docstring for the fields)."""

    name: str
    values: tuple[str, ...]
    edges: FloatArray
    bin_probs: FloatArray
    weights: FloatArray
    answers: FloatArray

    def __post_init__(self) -> None:
        k = len(self.values)
        edges = _ro(self.edges)
        probs = _ro(self.bin_probs)
        weights = _ro(self.weights)
        answers = _ro(self.answers)
        b = edges.size + 1
        what = f"observation model for {self.name!r}"
        if k < 2:
            raise CalibrationError(f"{what}: needs at least two values")
        if edges.ndim != 1 or np.any(np.diff(edges) <= 0) or not np.all(np.isfinite(edges)):
            raise CalibrationError(f"{what}: quality edges must be finite and increasing")
        if (
            probs.shape != (b,)
            or not np.all(np.isfinite(probs))  # NaN passes every comparison below
            or np.any(probs < 0)
            or abs(probs.sum() - 1.0) > 1e-6
        ):
            raise CalibrationError(f"{what}: bin_probs must be {b} probabilities summing to 1")
        if weights.shape != (b,) or np.any(~(weights >= 0) | (weights > 1)):
            raise CalibrationError(f"{what}: weights must be {b} numbers in [0, 1]")
        if answers.ndim != 4 or answers.shape[:2] != (b, k) or answers.shape[3] != k:
            raise CalibrationError(f"{what}: answers must have shape ({b}, {k}, S, {k})")
        if answers.shape[2] < 1 or not np.all(np.isfinite(answers)) or np.any(answers < 0):
            raise CalibrationError(f"{what}: answers must hold S >= 1 non-negative distributions")
        if np.any(np.abs(answers.sum(axis=-1) - 1.0) > 1e-3):
            raise CalibrationError(f"{what}: every answer distribution must sum to 1")
        sums = answers.sum(axis=-1, keepdims=True)
        if np.any(np.abs(sums - 1.0) > 1e-12):  # renormalize only real drift: exact round trips
            answers = answers / sums
        if abs(probs.sum() - 1.0) > 1e-12:
            probs = probs / probs.sum()
        for field_name, arr in (
            ("edges", edges),
            ("bin_probs", probs),
            ("weights", weights),
            ("answers", answers),
        ):
            object.__setattr__(self, field_name, _ro(arr))
        object.__setattr__(self, "values", tuple(str(v) for v in self.values))

    @property
    def n_bins(self) -> int:
        return int(self.bin_probs.size)

    @property
    def n_samples(self) -> int:
        return int(self.answers.shape[2])

    def bin_of(self, quality: ArrayLike) -> NDArray[np.int64]:
        """Quality bin index (or indices) of image quality values."""
        return np.searchsorted(self.edges, np.asarray(quality, dtype=np.float64), side="right")

    def weight(self, quality: float) -> float:
        return float(self.weights[int(self.bin_of(quality))])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, AttributeObservationModel):
            return NotImplemented
        return (
            self.name == other.name
            and self.values == other.values
            and all(
                np.array_equal(getattr(self, f), getattr(other, f))
                for f in ("edges", "bin_probs", "weights", "answers")
            )
        )

    def __hash__(self) -> int:
        return hash((self.name, self.values, self.edges.tobytes(), self.weights.tobytes()))

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "values": list(self.values),
            "edges": self.edges.tolist(),
            "bin_probs": self.bin_probs.tolist(),
            "weights": self.weights.tolist(),
            "answers": self.answers.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AttributeObservationModel:
        try:
            return cls(
                name=str(data["name"]),
                values=tuple(data["values"]),
                edges=np.asarray(data["edges"], dtype=np.float64).reshape(-1),
                bin_probs=np.asarray(data["bin_probs"], dtype=np.float64),
                weights=np.asarray(data["weights"], dtype=np.float64),
                answers=np.asarray(data["answers"], dtype=np.float64),
            )
        except (KeyError, TypeError, ValueError, OverflowError, RecursionError) as exc:
            msg = " ".join(str(exc).split())[:200]
            raise CalibrationError(f"malformed attribute observation model: {msg}") from None


@dataclass(frozen=True, eq=False)
class SemanticObservationModel:
    """Per-attribute VLM observation models plus where they came from.

    `weight(attribute, quality)` is a reliability function for `SemanticBelief` (§III-C).
    """

    attributes: tuple[AttributeObservationModel, ...]
    source: str = "parametric-default"
    interface: str | None = None
    vocabulary: str | None = None

    def __post_init__(self) -> None:
        names = [a.name for a in self.attributes]
        if not names or len(set(names)) != len(names):
            raise CalibrationError("an observation model needs distinct attributes")
        object.__setattr__(self, "attributes", tuple(self.attributes))

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.attributes)

    def __getitem__(self, attribute: str) -> AttributeObservationModel:
        for a in self.attributes:
            if a.name == attribute:
                return a
        raise CalibrationError(
            f"observation model has no attribute {attribute!r}; known: "
            f"{', '.join(self.attribute_names)}"
        )

    def weight(self, attribute: str, quality: float) -> float:
        """Reliability weight w ∈ [0, 1] of an answer about `attribute` at image `quality`."""
        return self[attribute].weight(quality)

    def __call__(self, attribute: str, quality: float) -> float:
        return self.weight(attribute, quality)

    def check_vocabulary(self, vocabulary: Vocabulary) -> None:
        """Raise `CalibrationError` unless every family of `vocabulary` is modelled, same values."""
        for fam in vocabulary:
            model = self[fam.name]
            if model.values != fam.values:
                raise CalibrationError(
                    f"observation model values for {fam.name!r} are {list(model.values)}, "
                    f"the vocabulary has {list(fam.values)}"
                )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SemanticObservationModel):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.source, self.attributes))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "vlmsearch.semantic_observation_model",
            "version": MODEL_FORMAT_VERSION,
            "source": self.source,
            "interface": self.interface,
            "vocabulary": self.vocabulary,
            "attributes": [a.to_dict() for a in self.attributes],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SemanticObservationModel:
        if not isinstance(data, Mapping):
            raise CalibrationError("an observation model must be a JSON object")
        version = data.get("version")
        if version != MODEL_FORMAT_VERSION:
            raise CalibrationError(
                f"observation model format version {version!r} is not supported "
                f"(expected {MODEL_FORMAT_VERSION})"
            )
        attrs = data.get("attributes")
        if not isinstance(attrs, Sequence) or isinstance(attrs, str | bytes):
            raise CalibrationError("observation model needs a list of attributes")
        return cls(
            attributes=tuple(AttributeObservationModel.from_dict(a) for a in attrs),
            source=str(data.get("source", "unknown")),
            interface=None if data.get("interface") is None else str(data["interface"]),
            vocabulary=None if data.get("vocabulary") is None else str(data["vocabulary"]),
        )


def _chance_corrected(acc: float, k: int) -> float:
    return float(np.clip((acc - 1.0 / k) / (1.0 - 1.0 / k), 0.0, 1.0))


def default_observation_model(
    vocabulary: Vocabulary,
    rng: np.random.Generator | int | None = 0,
    *,
    n_samples: int = 32,
    quality_edges: Sequence[float] = DEFAULT_QUALITY_EDGES,
    accuracy: Mapping[str, Sequence[float]] | None = None,
    concentration: float = DEFAULT_CONCENTRATION,
) -> SemanticObservationModel:
    """The parametric stand-in observation model used when no calibration file is given.

    For every attribute family and quality bin b (equally likely bins, `quality_edges`):

    * an answer's expected probability on the true value is ``accuracy[family][b]``
      (`DEFAULT_ACCURACY`), the rest spread evenly: m = acc·e_v + (1 − acc)/(K − 1)·(1 − e_v);
    * the S = `n_samples` representative answers are draws q ~ Dirichlet(κ·K·m), κ =
      `concentration` — individual answers scatter around m, some peaked on a wrong value;
    * the reliability weight is chance-corrected accuracy, w_b = (acc_b − 1/K)/(1 − 1/K)
      clipped to [0, 1]: an answer no better than chance counts for nothing.

    `rng` (a Generator or a seed) draws the Dirichlet samples, so the model is reproducible.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    table = dict(DEFAULT_ACCURACY if accuracy is None else accuracy)
    edges = np.asarray(quality_edges, dtype=np.float64)
    b = edges.size + 1
    models = []
    for fam in vocabulary:
        acc = np.asarray(table.get(fam.name, table.get("default", DEFAULT_ACCURACY["default"])))
        if acc.size != b:
            raise CalibrationError(
                f"accuracy for {fam.name!r} needs {b} values (one per quality bin), got {acc.size}"
            )
        k = fam.k
        answers = np.empty((b, k, n_samples, k))
        for i in range(b):
            for v in range(k):
                mean = np.full(k, (1.0 - acc[i]) / (k - 1))
                mean[v] = acc[i]
                answers[i, v] = gen.dirichlet(concentration * k * mean, size=n_samples)
        answers = np.maximum(answers, 1e-12)
        answers /= answers.sum(axis=-1, keepdims=True)
        models.append(
            AttributeObservationModel(
                name=fam.name,
                values=fam.values,
                edges=edges,
                bin_probs=np.full(b, 1.0 / b),
                weights=np.array([_chance_corrected(float(a), k) for a in acc]),
                answers=answers,
            )
        )
    return SemanticObservationModel(
        attributes=tuple(models), source="parametric-default", vocabulary=vocabulary.name
    )
