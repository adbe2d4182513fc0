"""The VLM layer: backends (embedded offline model, OpenAI-compatible), the six
elicitation interfaces, malformed-answer errors and the response cache.

`query_vlm(backend, interface, image, attributes, seed=...)` is the one call
studies and episodes make; `EmbeddedVLM` is the offline default backend. Backends
(`BACKENDS`) and interfaces (`INTERFACES`) are registries that plugins extend through
the entry-point groups ``vlmsearch.backends`` and ``vlmsearch.interfaces``; backends
declare what they are in `Capabilities` (e.g. `local`, `pricing`; `is_local(backend)`).
"""

from __future__ import annotations

from vlmsearch.vlm.base import (
    AttributeQuery,
    Backend,
    BackendError,
    Capabilities,
    CapabilityError,
    Choice,
    SamplingParams,
    TokenLogprob,
    Usage,
    VLMRequest,
    VLMResponse,
    is_local,
)
from vlmsearch.vlm.cache import CachedBackend, ResponseCache, request_key
from vlmsearch.vlm.embedded import EmbeddedVLM, Percept, PerceptionConfig, read_question
from vlmsearch.vlm.errors import (
    PROBABILITY_SUM_TOLERANCE,
    AllZeroError,
    CacheMissError,
    InvalidScoreError,
    MalformedAnswerError,
    NotJSONError,
    ProbabilitySumError,
    RefusalError,
    SchemaError,
    TruncatedError,
    UnknownInterfaceError,
    UnknownValueError,
)
from vlmsearch.vlm.interfaces import (
    INTERFACES,
    TOKEN_LOGPROB_EPS,
    DirectProbability,
    DirectScore,
    ElicitationInterface,
    SamplingConsistency,
    TokenLogprobInterface,
    VerbalTop1,
    VerbalTopK,
    get_interface,
    interface_names,
)
from vlmsearch.vlm.pixels import segment_object
from vlmsearch.vlm.pricing import Pricing, price_for
from vlmsearch.vlm.quality import image_quality
from vlmsearch.vlm.query import BACKENDS, QueryResult, make_backend, query_vlm

__all__ = [
    "BACKENDS",
    "INTERFACES",
    "PROBABILITY_SUM_TOLERANCE",
    "TOKEN_LOGPROB_EPS",
    "AllZeroError",
    "AttributeQuery",
    "Backend",
    "BackendError",
    "CacheMissError",
    "CachedBackend",
    "Capabilities",
    "CapabilityError",
    "Choice",
    "DirectProbability",
    "DirectScore",
    "ElicitationInterface",
    "EmbeddedVLM",
    "InvalidScoreError",
    "MalformedAnswerError",
    "NotJSONError",
    "Percept",
    "PerceptionConfig",
    "Pricing",
    "ProbabilitySumError",
    "QueryResult",
    "RefusalError",
    "ResponseCache",
    "SamplingConsistency",
    "SamplingParams",
    "SchemaError",
    "TokenLogprob",
    "TokenLogprobInterface",
    "TruncatedError",
    "UnknownInterfaceError",
    "UnknownValueError",
    "Usage",
    "VLMRequest",
    "VLMResponse",
    "VerbalTop1",
    "VerbalTopK",
    "get_interface",
    "image_quality",
    "interface_names",
    "is_local",
    "make_backend",
    "price_for",
    "query_vlm",
    "read_question",
    "request_key",
    "segment_object",
]
