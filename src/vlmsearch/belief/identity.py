"""Target identity in odds space (paper §III-C, eq. 8–12): one module for belief, planner, agent.

Pure, vectorized functions from fused log-evidence Λ to the compatibility μ, the match odds
o = μ/(1 − μ), the identity posterior π over the discovered candidates and ∅, and the semantic
entropy in bits — plus the odds-sum form of eq. 10–12 that lets the planner change one
candidate's odds in O(1).

**Odds sums.** With every undiscovered hypothesis counted as one slot of odds 1 (an unseen
candidate is exactly a discovered one with μ = 1/2), the denominator of eq. 10–11 is
Z = Σ_k o_k + (N − N_t), and eq. 12 is the entropy of the odds vector over all N slots:

    H^sem = ln Z − Y / Z  nats,   Y = Σ_k o_k ln o_k   (an odds-1 slot adds 0 to Y).

Changing candidate j's odds from o_j to o' gives Z' = Z − o_j + o', Y' = Y − o_j ln o_j + o' ln o'
(`replace_odds`); discovering a new candidate with odds o' replaces one odds-1 slot
(`add_odds`). Then π_j' = o'/Z', every other π_k' = o_k/Z', π∅' = (N − N_t')/Z'
(`posterior_from_odds_sums`) and H' = `entropy_from_odds`(Z', Y') — no pass over the others.

**Log-sum-exp.** Eq. 8's normalizer is the usual max-shifted one written in numpy
(`log_partition`) rather than `scipy.special.logsumexp`: the planner and the agent call it on
tiny (N_t, K) arrays every step, where scipy costs ~65 µs a call against ~4 µs, and
`log_fused_value` needs the same shift on value-major arrays scipy cannot take. Both are
stable for any finite Λ (every exponent is ≤ 0 and the largest term is exactly 1); eq. 7's
floor on q keeps Λ finite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import entr

from vlmsearch.belief.errors import BeliefError
from vlmsearch.numerics import fdot

__all__ = [
    "add_odds",
    "check_n_total",
    "description_compatibility",
    "entropy_from_odds",
    "identity_posterior_from_odds",
    "log_compatibility",
    "log_fused_distribution",
    "log_fused_value",
    "log_partition",
    "odds",
    "odds_from_log_compatibility",
    "odds_from_log_evidence",
    "odds_sums",
    "odds_sums_batch",
    "posterior_from_odds_sums",
    "replace_odds",
]

FloatArray = NDArray[np.float64]

#: Clip of the compatibility μ to [EPS_MU, 1 − EPS_MU] in eq. 9 so the odds μ/(1−μ) of
#: eq. 10 stay finite (at most ~1e6) and no single answer can make a candidate certain:
#: with N = 10 a candidate at the upper clip and the rest at the lower one has π ≈ 1 − 9e-12,
#: while the stopping threshold η = 0.95 needs only odds ≈ 19·(others), so the clip never
#: decides an episode. 1e-6 is also the NLL floor of the VLM metrics (DESIGN §5).
EPS_MU: float = 1e-6

_LN2 = math.log(2.0)


# ---------------------------------------------------------------------------------------------
# eq. 8: fused categorical belief


def log_partition(log_evidence: ArrayLike) -> FloatArray:
    """Eq. 8's log normalizer ln Σ_v exp Λ(v) along the last axis (max-shifted, numpy)."""
    lam = np.asarray(log_evidence, dtype=np.float64)
    top = lam.max(axis=-1)
    return top + np.log(np.exp(lam - top[..., None]).sum(axis=-1))


def log_fused_distribution(log_evidence: ArrayLike) -> FloatArray:
    """Eq. 8 in log space: ln p(v) = Λ(v) − ln Σ_v' exp Λ(v'), along the last axis."""
    lam = np.asarray(log_evidence, dtype=np.float64)
    return lam - log_partition(lam)[..., None]


def fused_distribution(log_evidence: ArrayLike) -> FloatArray:
    """Eq. 8: p(v) = exp Λ(v) / Σ_v' exp Λ(v'), a stable softmax along the last axis."""
    lam = np.asarray(log_evidence, dtype=np.float64)
    z = lam - lam.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


#: One described attribute's desired value: its index d_a (crisp) or weights D_a(v) over V_a.
Target = int | Sequence[float]


def _is_index(d: Target) -> bool:
    return isinstance(d, (int, np.integer))


def log_fused_value(values: Sequence[FloatArray], d: Target) -> FloatArray:
    """Eq. 8 in log space for one value, Λ given value-major: ln p(d) from Λ(v) = values[v].

    `values[v]` are same-shape arrays (any shape), one per value of the attribute — the
    layout of the planner's hypothetical answers, which would otherwise need a stacking copy.
    Equals ``log_fused_distribution(stack(values, -1))[..., d]`` up to rounding (the max is
    subtracted first here). With weights `d` = D_a (eq. 9 over a weighted description) it is
    ln Σ_v D_a(v) p(v).
    """
    top = values[0]
    for v in values[1:]:
        top = np.maximum(top, v)
    total = np.exp(values[0] - top)
    for v in values[1:]:
        total += np.exp(v - top)
    if _is_index(d):
        return values[int(d)] - top - np.log(total)  # type: ignore[arg-type]
    mass = np.zeros_like(total)
    for v, w in zip(values, d, strict=True):  # type: ignore[arg-type]
        if w > 0.0:
            mass += w * np.exp(v - top)
    with np.errstate(divide="ignore"):
        return np.log(mass) - np.log(total)


# ---------------------------------------------------------------------------------------------
# eq. 9: compatibility with the description


def compatibility(p_described: ArrayLike) -> FloatArray:
    """Eq. 9: μ = Π_{a∈A_D} p^a(d_a), clipped to [EPS_MU, 1 − EPS_MU].

    `p_described` (..., |A_D|) holds each described attribute's fused probability of the
    desired value; the product runs over the last axis.
    """
    p = np.asarray(p_described, dtype=np.float64)
    return np.clip(np.prod(p, axis=-1), EPS_MU, 1.0 - EPS_MU)


def description_compatibility(
    p_described: Sequence[ArrayLike], weights: Sequence[ArrayLike]
) -> FloatArray:
    """Eq. 9 for a weighted description: μ = Π_{a∈A_D} Σ_v D_a(v) p^a(v), clipped like eq. 9.

    `p_described[i]` is the (..., K_a) fused distribution of described attribute i and
    `weights[i]` its weights D_a (K_a,) in [0, 1]. With every D_a one value (a one-hot
    vector) this is `compatibility` of the desired values' probabilities.
    """
    if len(p_described) != len(weights):
        raise BeliefError("need one weight vector per described attribute")
    mu: FloatArray | float = 1.0
    for p, w in zip(p_described, weights, strict=True):
        mu = mu * fdot(np.asarray(p, dtype=np.float64), np.asarray(w, dtype=np.float64))
    return np.clip(np.asarray(mu, dtype=np.float64), EPS_MU, 1.0 - EPS_MU)


def _log_mass(lam: FloatArray, d: Target) -> FloatArray:
    """ln Σ_v D(v) exp Λ(v) over the last axis (Λ[..., d] for an index)."""
    if _is_index(d):
        return lam[..., int(d)]  # type: ignore[arg-type,index]
    w = np.asarray(d, dtype=np.float64)
    if w.shape != lam.shape[-1:]:
        raise BeliefError(f"weights of shape {w.shape} for {lam.shape[-1]} values")
    keep = w > 0.0
    sub = lam[..., keep] + np.log(w[keep])
    top = sub.max(axis=-1)
    return top + np.log(np.exp(sub - top[..., None]).sum(axis=-1))


def log_compatibility(
    log_evidence: Sequence[ArrayLike], targets: Sequence[Target]
) -> FloatArray | float:
    """Eq. 8–9 in log space, unclipped: ln μ = Σ_a (ln Σ_v D_a(v) exp Λ_a(v) − ln Σ_v exp Λ_a(v)).

    `log_evidence[i]` is a (..., K_a) Λ array of described attribute i and `targets[i]` the
    index of its desired value d_a (then the first term is Λ_a[d_a], the paper's eq. 9) or
    its weights D_a over V_a; leading axes broadcast (no attributes: 0.0).
    """
    if len(log_evidence) != len(targets):
        raise BeliefError("need one target index per described attribute")
    log_mu: FloatArray | float = 0.0
    for lam, d in zip(log_evidence, targets, strict=True):
        lam_arr = np.asarray(lam, dtype=np.float64)
        log_mu = log_mu + (_log_mass(lam_arr, d) - log_partition(lam_arr))
    return log_mu


def compatibility_from_log_evidence(
    log_evidence: Sequence[ArrayLike], targets: Sequence[Target]
) -> FloatArray:
    """Eq. 8–9 in one step: μ = Π_a softmax(Λ_a)[d_a], clipped like `compatibility`.

    Computed in log space (`log_compatibility`), which equals the product of eq. 8
    probabilities.
    """
    log_mu = log_compatibility(log_evidence, targets)
    return np.clip(np.exp(np.asarray(log_mu, dtype=np.float64)), EPS_MU, 1.0 - EPS_MU)


# ---------------------------------------------------------------------------------------------
# eq. 10-11: odds and the identity posterior


def check_n_total(n_total: int, n_t: int) -> int:
    """N as an int, checked: a positive integer no smaller than N_t (else `BeliefError`)."""
    n = int(n_total)
    if n != n_total or n < 1:
        raise BeliefError(f"n_total must be a positive integer, got {n_total!r}")
    if n_t > n:
        raise BeliefError(f"{n_t} discovered candidates exceed the known total N = {n}")
    return n


def odds(mu: ArrayLike) -> FloatArray:
    """Eq. 10's match odds o = μ / (1 − μ), μ clipped to [EPS_MU, 1 − EPS_MU] first (NaN raises)."""
    m = np.asarray(mu, dtype=np.float64)
    if np.isnan(m).any():
        raise BeliefError("compatibilities must not be NaN")
    m = np.clip(m, EPS_MU, 1.0 - EPS_MU)
    return m / (1.0 - m)


def odds_from_log_compatibility(log_mu: ArrayLike) -> FloatArray:
    """Eq. 9–10 from ln μ: clip exp(ln μ) to [EPS_MU, 1 − EPS_MU], then o = μ / (1 − μ)."""
    mu = np.clip(np.exp(np.asarray(log_mu)), EPS_MU, 1.0 - EPS_MU)
    return mu / (1.0 - mu)


def odds_from_log_evidence(lam: Sequence[ArrayLike], targets: Sequence[Target]) -> FloatArray:
    """Eq. 8–10 odds μ/(1 − μ) from Λ arrays (..., K_a), μ clipped to [EPS_MU, 1 − EPS_MU].

    Bit for bit ``odds(compatibility_from_log_evidence(lam, targets))``.
    """
    return odds_from_log_compatibility(log_compatibility(lam, targets))


def identity_posterior_from_odds(o: ArrayLike, n_total: int) -> tuple[FloatArray, float]:
    """Eq. 10–11 from the odds (N_t,): π_j = o_j / (Σ_k o_k + (N − N_t)), π∅ = (N − N_t) / (…).

    N_t = 0 gives (empty array, 1.0); N_t = N gives π∅ = 0. N_t > N raises `BeliefError`.
    """
    o_arr = np.asarray(o, dtype=np.float64)
    if o_arr.ndim != 1:
        raise BeliefError(f"odds must be a 1-D array, got shape {o_arr.shape}")
    n = check_n_total(n_total, o_arr.size)
    if o_arr.size == 0:
        return np.zeros(0, dtype=np.float64), 1.0
    rest = float(n - o_arr.size)
    den = o_arr.sum() + rest
    return o_arr / den, float(rest / den)


def identity_posterior(mu: ArrayLike, n_total: int) -> tuple[FloatArray, float]:
    """Eq. 10–11: identity posterior over the N_t discovered candidates and ∅.

    With odds o_j = μ_j / (1 − μ_j) (μ clipped to [EPS_MU, 1 − EPS_MU] first, so μ ∈ {0, 1}
    is safe), π_j = o_j / (Σ_k o_k + (N − N_t)) and π∅ = (N − N_t) / (Σ_k o_k + (N − N_t)).
    N_t = 0 gives (empty array, 1.0); N_t = N gives π∅ = 0. N_t > N raises `BeliefError`.
    """
    m = np.asarray(mu, dtype=np.float64)
    if m.ndim != 1:
        raise BeliefError(f"mu must be a 1-D array of compatibilities, got shape {m.shape}")
    check_n_total(n_total, m.size)
    return identity_posterior_from_odds(odds(m), n_total)


def _rest_per_row(
    n_total: int, b: int, n_t: int, n_discovered: ArrayLike | None
) -> tuple[FloatArray, NDArray[np.int64] | None]:
    """(N − N_t per row as floats, the checked per-row N_t or None) for the batch functions."""
    if n_discovered is None:
        n = check_n_total(n_total, n_t)
        return np.full(b, float(n - n_t)), None
    nd = np.asarray(n_discovered)
    if nd.shape != (b,):
        raise BeliefError(f"n_discovered must have shape ({b},), got {nd.shape}")
    if nd.size and (nd.min() < 0 or nd.max() > n_t):
        raise BeliefError(f"n_discovered must lie in [0, {n_t}]")
    n = check_n_total(n_total, int(nd.max()) if nd.size else 0)
    return (n - nd).astype(np.float64), nd


def identity_posterior_batch(
    mu: ArrayLike, n_total: int, n_discovered: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """Eq. 10–11 for a batch: `mu` (B, N_t) → (π (B, N_t), π∅ (B,)).

    `n_discovered` (B,), optional, says row b has only its first n_discovered[b] columns
    discovered (the rest are ignored and get π = 0), so rows with different N_t share one
    array. Without it every row has N_t = mu.shape[1].
    """
    m = np.asarray(mu, dtype=np.float64)
    if m.ndim != 2:
        raise BeliefError(f"mu must be a (B, N_t) array, got shape {m.shape}")
    b, n_t = m.shape
    o = odds(m)
    rest, nd = _rest_per_row(n_total, b, n_t, n_discovered)
    if nd is not None:
        o = np.where(np.arange(n_t)[None, :] < nd[:, None], o, 0.0)
    den = o.sum(axis=1) + rest
    return o / den[:, None], rest / den


# ---------------------------------------------------------------------------------------------
# eq. 12: semantic entropy


def semantic_entropy(pi_candidates: ArrayLike, pi_undiscovered: float, n_total: int) -> float:
    """Eq. 12 in bits: −Σ_j π_j log2 π_j − π∅ log2 π∅ + π∅ log2(N − N_t).

    0·log 0 = 0. When N_t = N the last two terms vanish (whatever π∅ is). The value equals
    the entropy over all N candidates with π∅ spread evenly over the undiscovered ones, so it
    lies in [0, log2 N].
    """
    pi = np.asarray(pi_candidates, dtype=np.float64)
    if pi.ndim != 1:
        raise BeliefError(f"pi_candidates must be 1-D, got shape {pi.shape}")
    n = check_n_total(n_total, pi.size)
    h = float(entr(pi).sum()) / _LN2
    rest = n - pi.size
    if rest > 0:
        p0 = float(pi_undiscovered)
        h += float(entr(p0)) / _LN2 + p0 * math.log2(rest)
    return h


def semantic_entropy_batch(
    pi_candidates: ArrayLike,
    pi_undiscovered: ArrayLike,
    n_total: int,
    n_discovered: ArrayLike | None = None,
) -> FloatArray:
    """Eq. 12 for a batch: π (B, N_t), π∅ (B,) → entropies (B,) in bits.

    `n_discovered` (B,), optional, gives each row's own N_t (columns past it must hold
    π = 0, as `identity_posterior_batch` returns them); default N_t = pi.shape[1] for all.
    """
    pi = np.asarray(pi_candidates, dtype=np.float64)
    p0 = np.asarray(pi_undiscovered, dtype=np.float64)
    if pi.ndim != 2 or p0.shape != (pi.shape[0],):
        raise BeliefError(
            f"need pi (B, N_t) and pi_undiscovered (B,), got {pi.shape} and {p0.shape}"
        )
    rest, _ = _rest_per_row(n_total, pi.shape[0], pi.shape[1], n_discovered)
    h = entr(pi).sum(axis=1) / _LN2
    has_rest = rest > 0
    tail = entr(p0) / _LN2 + p0 * np.log2(np.where(has_rest, rest, 1.0))
    return h + np.where(has_rest, tail, 0.0)


# ---------------------------------------------------------------------------------------------
# eq. 10-12 in odds sums: O(1) updates for the planner


def odds_sums(o: ArrayLike, n_total: int) -> tuple[float, float]:
    """(Z, Y) = (Σ_k o_k + (N − N_t), Σ_k o_k ln o_k) of the discovered odds o (N_t,)."""
    o_arr = np.asarray(o, dtype=np.float64)
    z = float(o_arr.sum()) + (n_total - o_arr.size)
    y = float((o_arr * np.log(o_arr)).sum())
    return z, y


def odds_sums_batch(
    o: ArrayLike, n_total: int, discovered: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """(Z, Y), each (B,), for odds rows (B, M) of which only `discovered` (B, M) entries count.

    Without `discovered` every entry counts (N_t = M for every row).
    """
    o_arr = np.asarray(o, dtype=np.float64)
    if o_arr.ndim != 2:
        raise BeliefError(f"odds must be a (B, M) array, got shape {o_arr.shape}")
    if discovered is None:
        return o_arr.sum(axis=1) + (n_total - o_arr.shape[1]), (o_arr * np.log(o_arr)).sum(axis=1)
    mask = np.asarray(discovered, dtype=bool)
    kept = np.where(mask, o_arr, 0.0)
    z = kept.sum(axis=1) + (n_total - mask.sum(axis=1))
    y = (np.where(mask, kept * np.log(np.where(mask, kept, 1.0)), 0.0)).sum(axis=1)
    return z, y


def entropy_from_odds(z: ArrayLike, y: ArrayLike) -> FloatArray:
    """Eq. 12 in bits from the odds sums Z and Y: (ln Z − Y / Z) / ln 2, elementwise."""
    z_arr = np.asarray(z, dtype=np.float64)
    return (np.log(z_arr) - np.asarray(y, dtype=np.float64) / z_arr) / _LN2


def replace_odds(
    z: ArrayLike, y: ArrayLike, o_old: ArrayLike, o_new: ArrayLike, olo_new: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """O(1) eq. 10–12 update: the odds sums (Z', Y') once one odds value o_old becomes o_new.

    Z' = (Z − o_old) + o_new and Y' = (Y − o_old ln o_old) + o' ln o'. `o_old` (shape A) names
    the candidate(s) changed; `o_new` (shape A + S) holds hypothetical values for each, along
    trailing axes. `olo_new` is o' ln o' (default computed from o_new); pass a mean of o ln o
    when o_new is itself a bin mean. Follow with `entropy_from_odds` and
    `posterior_from_odds_sums`; N − N_t does not change.

    Accuracy: the subtractions cancel digits when o_old dominates the sums (absolute error
    about 2⁻⁵² · max(Z, |Y|) / Z' nats). With all odds in [1/19, 19] that is below 1e-12 bits;
    replacing a candidate at the 1e6 odds clip by a small value while the rest of Z is tiny
    costs up to ~1e-4 bits — acceptable for the planner's Monte Carlo tables, not for exact
    bookkeeping (recompute with `odds_sums` there).
    """
    o_old_arr = np.asarray(o_old, dtype=np.float64)
    o_new_arr = np.asarray(o_new, dtype=np.float64)
    lift = (slice(None),) * o_old_arr.ndim + (None,) * (o_new_arr.ndim - o_old_arr.ndim)
    z_rest = (np.asarray(z, dtype=np.float64) - o_old_arr)[lift]
    y_rest = (np.asarray(y, dtype=np.float64) - o_old_arr * np.log(o_old_arr))[lift]
    if olo_new is None:
        olo_new = o_new_arr * np.log(o_new_arr)
    return z_rest + o_new_arr, y_rest + np.asarray(olo_new, dtype=np.float64)


def add_odds(
    z: ArrayLike, y: ArrayLike, o_new: ArrayLike, olo_new: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """O(1) eq. 10–12 update for a discovery: a new candidate with odds o_new joins.

    It replaces one odds-1 undiscovered slot (`replace_odds` with o_old = 1), so N − N_t
    drops by one: Z' = (Z − 1) + o_new, Y' = Y + o' ln o'.
    """
    return replace_odds(z, y, 1.0, o_new, olo_new)


def posterior_from_odds_sums(
    o: ArrayLike, z: ArrayLike, n_undiscovered: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Eq. 10–11 given the denominator Z: (π = o / Z, π∅ = (N − N_t) / Z), elementwise.

    `o` may be any candidate's odds (a changed one's hypothetical o' or an unchanged o_k with
    Z' broadcast against it).
    """
    z_arr = np.asarray(z, dtype=np.float64)
    return np.asarray(o, dtype=np.float64) / z_arr, np.asarray(n_undiscovered) / z_arr
