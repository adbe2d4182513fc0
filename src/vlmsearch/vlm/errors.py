"""Typed errors for VLM answers that cannot become a distribution, and for cache replay.

Every malformed answer raises one subclass of `MalformedAnswerError` that keeps the
raw model text in `.raw` for debugging; `query_vlm` returns it (the episode goes on
and nothing is fused) instead of raising.
"""

from __future__ import annotations

from vlmsearch.errors import VlmsearchError

__all__: list[str] = []

#: Direct-Probability answers whose probabilities for one attribute sum outside
#: [1 - tol, 1 + tol] are rejected rather than renormalized: a sum of 0.4 or 2.0
#: means the model did not answer with a distribution (rounding to 2 decimals
#: moves a sum by at most K * 0.005).
PROBABILITY_SUM_TOLERANCE = 0.5


class MalformedAnswerError(VlmsearchError, ValueError):
    """A VLM answer that cannot be parsed into a categorical distribution.

    `raw` is the offending answer text (kept verbatim, possibly long); the message
    says what was wrong in one line.
    """

    def __init__(self, message: str, raw: str = "") -> None:
        super().__init__(message)
        self.raw = raw

    def __reduce__(self) -> tuple[type[MalformedAnswerError], tuple[str, str]]:
        # Keep `raw` across pickling (process pools return errors inside results).
        return (type(self), (str(self), self.raw))


class NotJSONError(MalformedAnswerError):
    """The answer is not JSON (or not a single label for Token-Logprob)."""


class SchemaError(MalformedAnswerError):
    """The JSON has the wrong shape: missing keys, wrong types, duplicate or extra entries."""


class UnknownValueError(MalformedAnswerError):
    """The answer names a value that is not in the attribute's value set V."""


class InvalidScoreError(MalformedAnswerError):
    """A score, probability or confidence is negative, NaN, infinite or out of range."""


class AllZeroError(MalformedAnswerError):
    """Every score (or probability) for an attribute is zero, so nothing can be normalized."""


class ProbabilitySumError(MalformedAnswerError):
    """Probabilities for one attribute sum outside 1 +/- `PROBABILITY_SUM_TOLERANCE`."""


class RefusalError(MalformedAnswerError):
    """The model refused, answered nothing, or returned a `refusal` field."""


class TruncatedError(MalformedAnswerError):
    """The answer was cut off (finish_reason "length", or JSON that ends mid-way)."""


class UnknownInterfaceError(VlmsearchError, ValueError):
    """No elicitation interface is registered under the requested name."""


class CacheMissError(VlmsearchError, LookupError):
    """Replay mode found no cached response for a request (the backend is never called)."""
