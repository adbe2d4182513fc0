"""Reliability weights w_t^a ∈ [0, 1] of eq. 7 (§III-C): how much one VLM answer counts.

`as_reliability` turns a constant, a per-attribute mapping or a fitted callable into one
checked `ReliabilityFn`; the semantic belief calls it once per fused answer.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from numbers import Real
from typing import Protocol, runtime_checkable

import numpy as np

from vlmsearch.belief.errors import BeliefError
from vlmsearch.errors import ConfigError

__all__ = [
    "check_covers",
]


@runtime_checkable
class ReliabilityFn(Protocol):
    """w_t^a = f(attribute, quality) ∈ [0, 1]: how much one VLM answer counts in eq. 7."""

    def __call__(self, attribute: str, quality: float) -> float: ...


def _check_weight(w: float, what: str, error: type[Exception]) -> float:
    try:
        wf = float(w)
    except (TypeError, ValueError):
        raise error(f"{what} must be a number in [0, 1], got {w!r}") from None
    if not (0.0 <= wf <= 1.0):  # also rejects NaN
        raise error(f"{what} must be in [0, 1], got {w!r}")
    return wf


class _ConstantReliability:
    def __init__(self, w: float) -> None:
        self.w = w

    def __call__(self, attribute: str, quality: float) -> float:
        return self.w

    def __repr__(self) -> str:
        return f"ConstantReliability({self.w})"


class _PerAttributeReliability:
    def __init__(self, weights: Mapping[str, float]) -> None:
        self.weights = dict(weights)

    def __call__(self, attribute: str, quality: float) -> float:
        try:
            return self.weights[attribute]
        except KeyError:
            raise BeliefError(f"no reliability weight for attribute {attribute!r}") from None

    def __repr__(self) -> str:
        return f"PerAttributeReliability({self.weights})"


class _CheckedReliability:
    def __init__(self, fn: Callable[[str, float], float]) -> None:
        self.fn = fn

    def __call__(self, attribute: str, quality: float) -> float:
        return _check_weight(
            self.fn(attribute, quality), f"reliability weight for {attribute!r}", BeliefError
        )

    def __repr__(self) -> str:
        return f"CheckedReliability({self.fn!r})"


def as_reliability(
    w: float | Mapping[str, float] | Callable[[str, float], float],
) -> ReliabilityFn:
    """Turn a weight spec into a `ReliabilityFn` (§III-C).

    A number is a constant weight for every attribute and quality; a mapping gives one
    constant per attribute; a callable ``(attribute, quality) -> float`` is used as is (e.g. a
    fitted calibration), its results checked on every call. Constants outside [0, 1] or NaN
    raise `ConfigError` now; a callable returning such a value raises `BeliefError` then.
    """
    if isinstance(w, _ConstantReliability | _PerAttributeReliability | _CheckedReliability):
        return w
    if isinstance(w, bool):
        raise ConfigError("reliability weight must be a number in [0, 1], got a bool")
    if isinstance(w, Real | np.floating | np.integer):
        return _ConstantReliability(_check_weight(w, "reliability weight", ConfigError))
    if isinstance(w, Mapping):
        return _PerAttributeReliability(
            {
                str(a): _check_weight(v, f"reliability weight for {a!r}", ConfigError)
                for a, v in w.items()
            }
        )
    if callable(w):
        return _CheckedReliability(w)
    raise ConfigError(f"reliability must be a number, a mapping or a callable, got {w!r}")


def check_covers(reliability: ReliabilityFn, attributes: Iterable[str]) -> None:
    """`ConfigError` if a per-attribute mapping lacks a weight for one of `attributes`."""
    if isinstance(reliability, _PerAttributeReliability):
        missing = [a for a in attributes if a not in reliability.weights]
        if missing:
            raise ConfigError(f"reliability weights missing for: {', '.join(missing)}")
