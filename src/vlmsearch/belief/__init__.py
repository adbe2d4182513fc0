"""The agent's two beliefs: where candidates are (spatial) and which one is the target.

`SpatialBelief` is the Bernoulli occupancy map of §III-A; `SemanticBelief` the fused VLM
evidence and identity posterior of §III-C. Both measure uncertainty in bits.
"""

from __future__ import annotations

from vlmsearch.belief.errors import BeliefError
from vlmsearch.belief.identity import (
    EPS_MU,
    compatibility,
    compatibility_from_log_evidence,
    fused_distribution,
    identity_posterior_batch,
    semantic_entropy_batch,
)
from vlmsearch.belief.reliability import ReliabilityFn, as_reliability
from vlmsearch.belief.semantic import (
    EPS_Q,
    SemanticBelief,
    fuse_log_evidence,
    identity_posterior,
    semantic_entropy,
)
from vlmsearch.belief.spatial import (
    SpatialBelief,
    bernoulli_update,
    binary_entropy,
    expected_entropy_after_looks,
    expected_entropy_table,
)

__all__ = [
    "EPS_MU",
    "EPS_Q",
    "BeliefError",
    "ReliabilityFn",
    "SemanticBelief",
    "SpatialBelief",
    "as_reliability",
    "bernoulli_update",
    "binary_entropy",
    "compatibility",
    "compatibility_from_log_evidence",
    "expected_entropy_after_looks",
    "expected_entropy_table",
    "fuse_log_evidence",
    "fused_distribution",
    "identity_posterior",
    "identity_posterior_batch",
    "semantic_entropy",
    "semantic_entropy_batch",
]
