"""The VLM layer: how the agent asks a vision-language model, and the models it asks.

`query_vlm(backend, interface, image, attributes, seed=...)` is the one call studies and
episodes make; `EmbeddedVLM` is the offline default backend. Backends (`BACKENDS`) and
interfaces (`INTERFACES`) are registries that plugins extend through the entry-point groups
``vlmsearch.backends`` and ``vlmsearch.interfaces``; backends declare what they are in
`Capabilities` (e.g. `local`, `pricing`; `is_local(backend)`).

Layout, one role per part:

* the front, what the agent and the studies call: `base` (the `Backend` protocol, requests,
  responses, capabilities), `query` (`query_vlm`, `BACKENDS`, `make_backend`), `errors`
  (malformed answers), `cache` and `cache_codec` (the response cache, a backend wrapper),
  `pricing`, `perception_pipeline` (the agent's camera-to-evidence pipeline) and `quality`
  (the agent's image-quality metric, `image_quality`, next to its user);
* `interfaces`: how to ask. One class per elicitation interface owns its prompt, JSON schema
  and parser, and nothing else: it knows no backend;
* `embedded`: the offline simulated VLM (perception, failure model) and its answer writers,
  one per interface name (`embedded.register_answer_writer`); it reads only the words of a
  request, and `query_vlm` refuses an interface it has no writer for
  (`embedded.NoAnswerWriterError`);
* `client`: the transport to a remote model (`OpenAIBackend`, its wire format, the rate
  limiter and usage meter);
* `serve`: an OpenAI-compatible server for any backend (``vlmsearch vlm serve``), request
  validation and the provider simulation (latency, rate limit) behind it;
* shared: `pixels`, the segmentation both the embedded VLM and `quality` read;
  `description_llm`, the LLM description parser (a client of `OpenAIBackend.complete_json`
  that `serve` answers); `family_proposal`, the families an LLM proposes for a description's
  unknown words (`serve` answers with a deterministic stand-in).

`interfaces`, `embedded` and `client` never import one another; of the front they use only
`base`, `errors`, `pricing` and `pixels` (`tests/vlm/test_layout.py`).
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
from vlmsearch.vlm.cache import CachedBackend, ResponseCache
from vlmsearch.vlm.cache_codec import request_key
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.embedded.perception import Percept
from vlmsearch.vlm.embedded.reading import read_question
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
from vlmsearch.vlm.interfaces import get_interface, interface_names
from vlmsearch.vlm.interfaces.base import INTERFACES, ElicitationInterface
from vlmsearch.vlm.interfaces.direct import DirectProbability, DirectScore
from vlmsearch.vlm.interfaces.sampling import SamplingConsistency
from vlmsearch.vlm.interfaces.token_logprob import TOKEN_LOGPROB_EPS, TokenLogprobInterface
from vlmsearch.vlm.interfaces.verbal import VerbalTop1, VerbalTopK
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
