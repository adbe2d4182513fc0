"""Semantic identity belief: fused attribute evidence and the identity posterior (§III-C).

`SemanticBelief` holds the per-candidate log-evidence Λ arrays and fuses VLM answers into
them (eq. 7); everything after Λ — fused distributions, compatibility, odds, the identity
posterior and its entropy (eq. 8–12) — is `belief.identity`, re-exported here. Candidates are
named by their cell (`world.grid.Cell`). Entropy in bits.

Batch recipe for a planner (thousands of hypothetical outcomes per step)::

    lam = belief.described_log_evidence()      # tuple over A_D of (N_t, K_a) arrays
    targets = belief.described_targets          # index of d_a in V_a, per described attribute
    # hypothetical outcome s observes candidate j with q_s (S, K_a), weight w:
    lam_j = fuse_log_evidence(lam[a][j], q_s, w)                  # (S, K_a), eq. 7
    mu = np.broadcast_to(belief.compatibilities(), (S, N_t)).copy()
    mu[:, j] = compatibility_from_log_evidence([lam_j, ...], targets)  # eq. 8-9
    pi, pi0 = identity_posterior_batch(mu, N)                      # eq. 10-11
    h = semantic_entropy_batch(pi, pi0, N)                         # eq. 12, (S,)

A not-yet-discovered candidate is exactly equivalent to a discovered one with μ = 1/2 (odds
1): it adds 1 to the denominator of eq. 10–11 like one unit of N − N_t, and eq. 12 equals the
full entropy over N hypotheses with π∅ split evenly over the N − N_t undiscovered ones. So a
hypothetical discovery can be modelled as a fixed-width (S, N) μ array whose undiscovered
slots hold 0.5 (or with the `n_discovered` argument of the batch functions); changing one
candidate's odds is O(1) with `identity.replace_odds` / `identity.add_odds`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlmsearch.belief.count import (
    Undiscovered,
    identity_posterior_mixture,
    semantic_entropy_mixture,
)
from vlmsearch.belief.errors import BeliefError
from vlmsearch.belief.identity import (
    compatibility_from_log_evidence,
    fused_distribution,
    identity_posterior,
    identity_posterior_batch,
    odds,
    semantic_entropy,
    semantic_entropy_batch,
)
from vlmsearch.belief.reliability import ReliabilityFn, as_reliability, check_covers
from vlmsearch.errors import ConfigError
from vlmsearch.world.attributes import Description, Target
from vlmsearch.world.grid import Cell
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "SUM_TOLERANCE",
    "identity_posterior",
    "semantic_entropy",
]

FloatArray = NDArray[np.float64]

#: Floor on q before the log of eq. 7 (natural log). A VLM that says 0 for the true value
#: must not make the belief irrecoverable: one such answer costs at most w·ln(1e-4) ≈ −9.2
#: nats against that value, which later answers can undo. 1e-4 lies below the resolution of
#: most interfaces (scores 0–10, two-decimal probabilities, sampling with +0.5 smoothing), so
#: it only bites on answers that claim an exact or near-exact zero (e.g. token log-probs).
EPS_Q: float = 1e-4

#: Largest |Σq − 1| an incoming distribution may have before it is rejected; smaller drift
#: (JSON rounding) is renormalized away.
SUM_TOLERANCE: float = 1e-3


def fuse_log_evidence(log_evidence: ArrayLike, q: ArrayLike, w: ArrayLike) -> FloatArray:
    """Eq. 7: Λ' = Λ + w · log max(q, EPS_Q), natural log, along the last (value) axis.

    `log_evidence` (..., K) and `q` (..., K) broadcast; `w` is a float or an array
    broadcasting against the leading axes (one weight per row). q is floored but **not**
    renormalized after flooring: that would only shift Λ by a per-row constant, which the
    softmax of eq. 8 ignores. w = 0 returns Λ unchanged, bit for bit.
    """
    lam = np.asarray(log_evidence, dtype=np.float64)
    w_arr = np.asarray(w, dtype=np.float64)
    if w_arr.ndim == 0 and float(w_arr) == 0.0:
        return np.broadcast_to(lam, np.broadcast_shapes(lam.shape, np.shape(q))).copy()
    logq = np.log(np.maximum(np.asarray(q, dtype=np.float64), EPS_Q))
    return lam + w_arr[..., None] * logq


class SemanticBelief:
    """Identity belief over the discovered candidates plus the undiscovered hypothesis ∅.

    State (arrays, for speed): for each attribute a of the vocabulary a (N, K_a) array of
    log-evidence Λ (natural log), row j = j-th discovered candidate in discovery order;
    rows past N_t are unused. A new candidate starts at Λ = 0 (uniform fused p). Attributes
    outside the description accumulate evidence too (for display) but do not enter μ.

    Candidates are named by their cell (x, y), a `Cell`: the agent and the planner read the
    ids back as cells. The belief itself only needs them hashable (a tuple of numpy ints is
    the same key as the plain-int cell).

    Parameters
    ----------
    vocabulary, description:
        The attribute families and the target description D (its attributes are A_D).
    n_total:
        The known number of candidates N.
    reliability:
        w_t^a: a constant in [0, 1], a per-attribute mapping, or a callable
        ``(attribute, quality) -> w`` (see `as_reliability`).
    grow:
        Allow discoveries beyond `n_total` (``assumed:K``): N is then max(K, N_t).

    With `undiscovered` set (an `belief.count.Undiscovered` block, the agent's ``unknown``
    count), eq. 10–12 use its mass m and correction c instead of N − N_t
    (`belief.count`); `n_total` is then the count prior's largest N.
    """

    def __init__(
        self,
        vocabulary: Vocabulary,
        description: Description,
        n_total: int,
        reliability: float | Mapping[str, float] | Callable[[str, float], float] = 1.0,
        grow: bool = False,
    ) -> None:
        by_attr = dict(zip(description.described, description.targets(vocabulary), strict=True))
        if int(n_total) != n_total or int(n_total) < 1:
            raise ConfigError(f"n_total must be a positive integer, got {n_total!r}")
        self.vocabulary = vocabulary
        self.description = description
        self.n_total = int(n_total)
        self.reliability: ReliabilityFn = as_reliability(reliability)
        check_covers(self.reliability, vocabulary.attribute_names)
        self._k = {f.name: f.k for f in vocabulary}
        names = vocabulary.attribute_names
        self.described_attributes: tuple[str, ...] = tuple(a for a in names if a in by_attr)
        #: per described attribute, the index of d_a (crisp) or the weights D_a over V_a
        self.described_targets: tuple[Target, ...] = tuple(
            by_attr[a] for a in self.described_attributes
        )
        self._lam: dict[str, FloatArray] = {
            f.name: np.zeros((self.n_total, f.k), dtype=np.float64) for f in vocabulary
        }
        self._n_obs = np.zeros(self.n_total, dtype=np.int64)
        self._ids: list[Cell] = []
        self._index: dict[Cell, int] = {}
        self.grow = bool(grow)
        self.undiscovered: Undiscovered | None = None

    # -- candidates ------------------------------------------------------------------------

    @property
    def n_discovered(self) -> int:
        """N_t, the number of discovered candidates."""
        return len(self._ids)

    @property
    def n_effective(self) -> int:
        """The N of eq. 10–12: `n_total`, or max(n_total, N_t) with `grow` (assumed:K)."""
        return max(self.n_total, len(self._ids)) if self.grow else self.n_total

    def can_discover(self) -> bool:
        """Whether one more candidate may join (always with `grow`)."""
        return self.grow or len(self._ids) < self.n_total

    def _grow_rows(self) -> None:
        rows = len(self._n_obs)
        if len(self._ids) < rows:
            return
        self._lam = {a: np.concatenate([lam, np.zeros_like(lam)]) for a, lam in self._lam.items()}
        self._n_obs = np.concatenate([self._n_obs, np.zeros_like(self._n_obs)])

    @property
    def candidate_ids(self) -> tuple[Cell, ...]:
        """Discovered candidate ids in discovery order (the row order of every array)."""
        return tuple(self._ids)

    def __contains__(self, candidate_id: object) -> bool:
        try:
            return candidate_id in self._index
        except TypeError:
            return False

    def index_of(self, candidate_id: Cell) -> int:
        """Row of a discovered candidate; `BeliefError` if unknown."""
        try:
            return self._index[candidate_id]
        except (KeyError, TypeError):
            raise BeliefError(f"unknown candidate {candidate_id!r}") from None

    def add_candidate(self, candidate_id: Cell) -> int:
        """Mark a candidate discovered (no evidence: uniform p); returns its row. Idempotent."""
        try:
            row = self._index.get(candidate_id)
        except TypeError:
            raise BeliefError(f"candidate id must be hashable, got {candidate_id!r}") from None
        if row is not None:
            return row
        if self.grow:
            self._grow_rows()
        elif len(self._ids) >= self.n_total:
            raise BeliefError(
                f"cannot discover candidate {candidate_id!r}: all N = {self.n_total} are known"
            )
        row = len(self._ids)
        self._ids.append(candidate_id)
        self._index[candidate_id] = row
        return row

    # -- evidence --------------------------------------------------------------------------

    def _check_distribution(self, attribute: str, q: ArrayLike) -> FloatArray:
        if attribute not in self._k:
            raise BeliefError(f"unknown attribute {attribute!r}; known: {', '.join(self._k)}")
        k = self._k[attribute]
        try:
            arr = np.array(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise BeliefError(f"distribution for {attribute!r} is not numeric") from None
        if arr.shape != (k,):
            raise BeliefError(
                f"distribution for {attribute!r} must have {k} values, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)) or arr.min() < 0.0:
            raise BeliefError(f"distribution for {attribute!r} must be finite and non-negative")
        total = float(arr.sum())
        if abs(total - 1.0) > SUM_TOLERANCE:
            raise BeliefError(f"distribution for {attribute!r} sums to {total}, not 1")
        return arr / total

    def update(
        self, candidate_id: Cell, distributions: Mapping[str, ArrayLike], quality: float = 1.0
    ) -> None:
        """Fuse one VLM observation of a candidate (eq. 7), adding the candidate if new.

        `distributions` maps attribute names to categorical q (K_a,) in vocabulary value
        order; any subset of attributes may be given. `quality` is the observation quality
        the reliability function expects (irrelevant for a constant weight). Everything is
        validated before anything changes: a bad attribute, length, sign, NaN or a sum off
        by more than `SUM_TOLERANCE` raises `BeliefError` and leaves the belief untouched.
        """
        checked = {a: self._check_distribution(a, q) for a, q in distributions.items()}
        weights = {a: self.reliability(a, quality) for a in checked}
        if candidate_id not in self and not self.can_discover():
            raise BeliefError(
                f"cannot discover candidate {candidate_id!r}: all N = {self.n_total} are known"
            )
        row = self.add_candidate(candidate_id)
        for a, q in checked.items():
            self._lam[a][row] = fuse_log_evidence(self._lam[a][row], q, weights[a])
        if checked:
            self._n_obs[row] += 1

    # -- queries ---------------------------------------------------------------------------

    def log_evidence(self, candidate_id: Cell) -> dict[str, FloatArray]:
        """Λ per attribute (copies) for one candidate."""
        row = self.index_of(candidate_id)
        return {a: lam[row].copy() for a, lam in self._lam.items()}

    def fused(self, candidate_id: Cell) -> dict[str, FloatArray]:
        """Eq. 8 fused distribution p^{j,a} for every attribute of the vocabulary."""
        row = self.index_of(candidate_id)
        return {a: fused_distribution(lam[row]) for a, lam in self._lam.items()}

    def observation_counts(self) -> NDArray[np.int64]:
        """How many observations were fused into each discovered candidate, shape (N_t,)."""
        return self._n_obs[: self.n_discovered].copy()

    def described_log_evidence(self) -> tuple[FloatArray, ...]:
        """Read-only (N_t, K_a) Λ arrays, one per described attribute (`described_attributes`).

        With `described_targets` this is everything the planner needs to evaluate
        hypothetical updates in batch with the pure functions (see the module docstring).
        """
        out = []
        for a in self.described_attributes:
            view = self._lam[a][: self.n_discovered].view()
            view.flags.writeable = False
            out.append(view)
        return tuple(out)

    def compatibilities(self) -> FloatArray:
        """Eq. 9 compatibility μ_j of every discovered candidate, shape (N_t,)."""
        return compatibility_from_log_evidence(
            self.described_log_evidence(), self.described_targets
        ).reshape(self.n_discovered)

    def posterior(self) -> tuple[tuple[Cell, ...], FloatArray, float]:
        """Eq. 10–11: (candidate ids, π over them (N_t,), π∅); π∅ = 1.0 before any discovery.

        With an `undiscovered` block: its mixture form (C3) of `belief.count`."""
        if self.undiscovered is not None:
            pi, pi0 = identity_posterior_mixture(odds(self.compatibilities()), self.undiscovered)
            return self.candidate_ids, pi, pi0
        pi, pi0 = identity_posterior(self.compatibilities(), self.n_effective)
        return self.candidate_ids, pi, pi0

    def entropy(self) -> float:
        """Eq. 12 semantic entropy H^sem in bits ((C4) of `belief.count` with a block)."""
        _, pi, pi0 = self.posterior()
        if self.undiscovered is not None:
            return semantic_entropy_mixture(pi, pi0, self.undiscovered)
        return semantic_entropy(pi, pi0, self.n_effective)

    def map_estimate(self) -> tuple[Cell | None, float]:
        """(argmax_j π_j, its probability) — eq. 19; (None, 0.0) before any discovery.

        Ties go to the earliest discovered candidate.
        """
        ids, pi, _ = self.posterior()
        if not ids:
            return None, 0.0
        j = int(np.argmax(pi))
        return ids[j], float(pi[j])

    # -- hypothetical updates (no mutation) ------------------------------------------------

    def posterior_if(
        self,
        updates: Mapping[Cell, Mapping[str, ArrayLike]],
        quality: float | Mapping[Cell, float] = 1.0,
    ) -> tuple[tuple[Cell, ...], FloatArray, FloatArray]:
        """Identity posterior after hypothetical observations, without changing the belief.

        `updates[candidate][attribute]` is q of shape (K_a,) or (S, K_a); row s of every
        array belongs to the same joint outcome s (S is broadcast, 1 if all are 1-D).
        Candidates not yet discovered are discovered hypothetically, appended in the order
        given. `quality` is one value or one per candidate. q is floored (EPS_Q) but not
        validated here — this is the planner's fast path. Returns (ids, π (S, N_t'), π∅ (S,)).
        """
        ids = list(self._ids)
        rows: dict[Cell, int] = {}
        for cid in updates:
            if cid in self._index:
                rows[cid] = self._index[cid]
            else:
                rows[cid] = len(ids)
                ids.append(cid)
        if len(ids) > self.n_total:
            raise BeliefError(f"hypothetical discoveries exceed N = {self.n_total}")
        shapes = [np.shape(q)[:-1] for upd in updates.values() for q in upd.values()]
        s = int(np.prod(np.broadcast_shapes((1,), *shapes)))
        n_t = len(ids)
        lam = [
            np.broadcast_to(self._lam[a][:n_t], (s, n_t, self._k[a])).copy()
            for a in self.described_attributes
        ]
        described = {a: i for i, a in enumerate(self.described_attributes)}
        for cid, upd in updates.items():
            if isinstance(quality, Mapping):
                if cid not in quality:
                    raise BeliefError(f"no quality given for candidate {cid!r}")
                qual = quality[cid]
            else:
                qual = quality
            for a, q in upd.items():
                if a not in self._k:
                    raise BeliefError(f"unknown attribute {a!r}")
                if a not in described:
                    continue
                i = described[a]
                w = self.reliability(a, qual)
                q_arr = np.broadcast_to(np.asarray(q, dtype=np.float64), (s, self._k[a]))
                lam[i][:, rows[cid]] = fuse_log_evidence(lam[i][:, rows[cid]], q_arr, w)
        mu = compatibility_from_log_evidence(lam, self.described_targets).reshape(s, n_t)
        pi, pi0 = identity_posterior_batch(mu, self.n_total)
        return tuple(ids), pi, pi0

    def entropy_if(
        self,
        updates: Mapping[Cell, Mapping[str, ArrayLike]],
        quality: float | Mapping[Cell, float] = 1.0,
    ) -> FloatArray:
        """Eq. 12 entropy (S,) in bits after the hypothetical observations of `posterior_if`."""
        _, pi, pi0 = self.posterior_if(updates, quality)
        return semantic_entropy_batch(pi, pi0, self.n_total)

    # -- copying ---------------------------------------------------------------------------

    def copy(self) -> SemanticBelief:
        """An independent copy (arrays copied; vocabulary, description, reliability shared)."""
        new = SemanticBelief.__new__(SemanticBelief)
        new.vocabulary = self.vocabulary
        new.description = self.description
        new.n_total = self.n_total
        new.reliability = self.reliability
        new._k = self._k
        new.described_attributes = self.described_attributes
        new.described_targets = self.described_targets
        new._lam = {a: lam.copy() for a, lam in self._lam.items()}
        new._n_obs = self._n_obs.copy()
        new._ids = list(self._ids)
        new._index = dict(self._index)
        new.grow = self.grow
        new.undiscovered = self.undiscovered
        return new

    def __repr__(self) -> str:
        return (
            f"SemanticBelief(description={str(self.description)!r}, n_total={self.n_total}, "
            f"n_discovered={self.n_discovered}, entropy={self.entropy():.3f} bits)"
        )
