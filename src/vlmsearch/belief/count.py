"""An unknown candidate count: eq. 10–12 as a mixture over the undiscovered count M.

The paper's eq. 10–12 put N − N_t undiscovered hypotheses at odds 1, with N known. Here N is
uncertain, with a prior P₀(N) (`CountPrior`: bounded uniform or a Poisson truncated to
N >= 1) and M = N − N_t undiscovered candidates. Derivation (docs/unknown_count.md):

**Count from occupancy.** The occupancy belief (eq. 3–5) starts every cell at ρ₀ and fuses
detections cell by cell; under that i.i.d. Bernoulli(ρ₀) prior the cell posteriors p_c are
independent, so the number of objects in the cells *without a discovered candidate* has the
Poisson-binomial law PB(k; {p_c}). A discovered candidate's cell is occupied for certain.
The i.i.d. prior puts Bin(N; N_g, ρ₀) on the total, and given the total every placement of
N objects in distinct cells is equally likely — the scenario model. So the likelihood of
the spatial data given N is PB(N − N_t) / Bin(N; N_g, ρ₀) up to a constant, and with the
count prior

    P_sp(N | Z^sp) ∝ P₀(N) · PB(N − N_t; {p_c}) / Bin(N; N_g, ρ₀),    N >= N_t   (C1)

(no data: PB = Bin and P_sp = P₀).

**Identity.** Exactly one of the N candidates is the target, uniformly a priori (1/N). With
o_k the odds of discovered candidate k (eq. 10) and the undiscovered ones at odds 1,
p(target = j, N | Z) ∝ P_sp(N) o_j / N and p(target undiscovered, N | Z) ∝ P_sp(N) M / N.
Summing over the N_t + 1 outcomes, semantic evidence reweights the count:

    p(N | Z) ∝ P_sp(N) · Z_N / N,   Z_N = Σ_k o_k + (N − N_t)                     (C2)

and summing over N, with q(M) ∝ P_sp(N_t + M) / (N_t + M) normalized,

    π_j = o_j / (Σ_k o_k + m),   π∅ = m / (Σ_k o_k + m),   m = E_q[M]              (C3)

— eq. 10–11 with the undiscovered mass N − N_t replaced by m. Eq. 12 is the entropy of
the target's identity with the undiscovered ones as N − N_t equal slots; here an
undiscovered target is named by (N, its slot), p(∅, N, slot) = p(∅, N) / M, so

    H^sem = −Σ_j π_j log π_j − π∅ log π∅ + π∅ (H(N | ∅) + E[log M | ∅])           (C4)
          = ln Z − (Y + c) / Z  nats,   Z = Σ_k o_k + m,  Y = Σ_k o_k ln o_k,
            c = Σ_M q(M) · M · ln q(M)  (<= 0),   p(N | ∅, Z) = q(M) M / m,

so the undiscovered block enters the odds sums as (m, c) instead of (N − N_t, 0), and the
entropy of a proper variable: no observation raises it in expectation, and learning how many
remain is worth information. A point-mass prior δ_N gives q = δ_{N − N_t}, m = N − N_t,
c = 0: eq. 10–12 exactly (tested to 1e-12).

**After a discovery** (the planner's G_new) N_t grows by one and the discovery's cell c
leaves PB: P_after(N) ∝ P₀(N) PB_{−c}(N − N_t − 1) / Bin(N). The planner has one table for
every cell, so c is given the occupancy p̄ = Σ p² / Σ p a discovery is expected in
(`remove_cell`); exact for a point mass (m − 1). The EIG planner and `semantic_eig_path`
use the blocks tabulated on a grid of p_c (`P_GRID`) instead, interpolated per cell.

`assumed:K` (a point mass at K) is defined for N_t > K by taking N = max(K, N_t): a
discovery beyond K raises the assumed total, leaving no undiscovered mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter
from scipy.special import entr, gammaln

from vlmsearch.belief.errors import BeliefError
from vlmsearch.config import count_support_max, parse_count_prior
from vlmsearch.errors import ConfigError

__all__ = [
    "CountPrior",
    "Undiscovered",
    "count_posterior",
    "count_weights",
    "grid_weights",
    "identity_posterior_mixture",
    "make_count_prior",
    "poisson_binomial",
    "remove_cell",
    "semantic_entropy_mixture",
    "undiscovered_mass",
    "undiscovered_mass_batch",
]

FloatArray = NDArray[np.float64]
_LN2 = math.log(2.0)


@dataclass(frozen=True)
class CountPrior:
    """P₀(N) on the integers `support` (ascending, >= 1), as normalized log-probabilities."""

    support: NDArray[np.int64]
    log_prob: FloatArray
    spec: str = ""
    _log_bin: dict[tuple[float, int], FloatArray] = field(
        default_factory=dict, repr=False, compare=False
    )

    @property
    def n_max(self) -> int:
        return int(self.support[-1])

    @property
    def mean(self) -> float:
        return float((np.exp(self.log_prob) * self.support).sum())

    @classmethod
    def point(cls, n: int) -> CountPrior:
        """δ_n: the paper's known N."""
        if int(n) < 1:
            raise ConfigError(f"a point-mass count needs N >= 1, got {n}")
        return cls(np.array([int(n)], dtype=np.int64), np.zeros(1), f"point:{int(n)}")


def make_count_prior(spec: str, n_cells: int) -> CountPrior:
    """``uniform:LO,HI`` or ``poisson:MEAN`` (truncated to 1 <= N <= `config.count_support_max`)."""
    kind, a, b = parse_count_prior(spec)
    if kind == "uniform":
        lo, hi = int(a), min(int(b), int(n_cells))
        if lo > hi:
            raise ConfigError(f"count_prior {spec!r}: no N in LO..HI fits {n_cells} cells")
        support = np.arange(lo, hi + 1, dtype=np.int64)
        return CountPrior(support, np.full(support.size, -math.log(support.size)), spec)
    lam = a
    n = np.arange(1, count_support_max(spec, n_cells) + 1, dtype=np.int64)
    logp = n * math.log(lam) - lam - gammaln(n + 1.0)
    top = logp.max()
    logp = logp - (top + math.log(np.exp(logp - top).sum()))
    return CountPrior(n, logp, spec)


def _convolve(a: FloatArray, b: FloatArray) -> FloatArray:
    """The full convolution of two short vectors, summed in a fixed order.

    ``np.convolve`` sums through BLAS (``ddot``), whose order depends on the CPU's kernel;
    the count belief feeds the planner's decisions, which must not (`numerics`).
    """
    out = np.zeros(a.size + b.size - 1)
    for j in range(b.size):
        out[j : j + a.size] += b[j] * a
    return out


def poisson_binomial(p: ArrayLike, k_max: int) -> FloatArray:
    """P(Σ_c B_c = k), k = 0..k_max, for independent Bernoulli(p_c) (mass above k_max dropped).

    Cells sharing a probability (most of a grid: every unseen cell is at ρ₀) form one
    binomial, so the cost is one convolution per distinct value.
    """
    arr = np.asarray(p, dtype=np.float64).ravel()
    k_max = int(k_max)
    if k_max < 0:
        return np.zeros(0)
    arr = arr[arr > 0.0]
    out = np.zeros(k_max + 1)
    out[0] = 1.0
    if arr.size == 0:
        return out
    vals, counts = np.unique(arr, return_counts=True)
    ones = int(counts[vals >= 1.0].sum())
    vals, counts = vals[vals < 1.0], counts[vals < 1.0]
    k = np.arange(k_max + 1, dtype=np.float64)[None, :]
    n = counts.astype(np.float64)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        logpmf = (
            gammaln(n + 1.0)
            - gammaln(k + 1.0)
            - gammaln(np.maximum(n - k, 0.0) + 1.0)
            + k * np.log(vals)[:, None]
            + (n - k) * np.log1p(-vals)[:, None]
        )
    pmf = np.where(k <= n, np.exp(logpmf), 0.0)
    for row in pmf:
        out = _convolve(out, row)[: k_max + 1]
    if ones:
        out = np.concatenate([np.zeros(ones), out])[: k_max + 1]
    return out


def _log_binomial(prior: CountPrior, rho0: float, n_cells: int) -> FloatArray:
    """ln Bin(N; N_g, ρ₀) on the prior's support (cached on the prior)."""
    key = (float(rho0), int(n_cells))
    cache = prior._log_bin
    if key not in cache:
        nf = prior.support.astype(np.float64)
        cache[key] = (
            gammaln(n_cells + 1.0)
            - gammaln(nf + 1.0)
            - gammaln(n_cells - nf + 1.0)
            + nf * math.log(rho0)
            + (n_cells - nf) * math.log1p(-rho0)
        )
    return cache[key]


def count_posterior(
    prior: CountPrior,
    pb: ArrayLike,
    n_discovered: int,
    rho0: float,
    n_cells: int,
) -> tuple[NDArray[np.int64], FloatArray]:
    """(C1): (N values, P_sp(N | Z^sp)) over the prior's support with N >= N_t.

    `pb[k]` = PB(k) of the cells without a discovered candidate (`poisson_binomial`, at
    least up to n_max − N_t); `rho0` in (0, 1) is the occupancy belief's prior. A support
    that cannot hold N_t, or spatial data impossible under every N, raises `BeliefError`.
    """
    n_t = int(n_discovered)
    keep = prior.support >= n_t
    if not keep.any():
        raise BeliefError(
            f"{n_t} discovered candidates exceed the count prior's support "
            f"(N <= {prior.n_max}, {prior.spec})"
        )
    n = prior.support[keep]
    if len(n) == 1:  # a point mass: no spatial data can move it
        return n, np.ones(1)
    pb_arr = np.asarray(pb, dtype=np.float64)
    if not 0.0 < rho0 < 1.0:
        raise BeliefError(f"the occupancy prior must lie in (0, 1), got {rho0}")
    k = n - n_t
    pk = np.where(k < pb_arr.size, pb_arr[np.minimum(k, pb_arr.size - 1)], 0.0)
    with np.errstate(divide="ignore"):
        logw = (prior.log_prob - _log_binomial(prior, rho0, n_cells))[keep] + np.log(pk)
    if not np.isfinite(logw).any():
        raise BeliefError("the spatial data are impossible under every N of the count prior")
    w = np.exp(logw - logw.max())
    return n, w / w.sum()


@dataclass(frozen=True)
class Undiscovered:
    """The undiscovered block (m, c) of (C3)–(C4) now and after one more discovery.

    m = E_q[M] and c = Σ q(M) M ln q(M) (nats); a point mass has m = N − N_t and c = 0
    (eq. 10–12); `possible` is m > 0.
    """

    m: float
    c: float
    m_next: float
    c_next: float
    #: The block after a discovery in a cell of occupancy p_grid[i]: (m_grid[i], c_grid[i])
    #: (empty for a point mass, where every cell gives (m − 1, 0)).
    p_grid: tuple[float, ...] = ()
    m_grid: tuple[float, ...] = ()
    c_grid: tuple[float, ...] = ()

    @property
    def possible(self) -> bool:
        return self.m > 0.0

    @classmethod
    def point(cls, n_undiscovered: int) -> Undiscovered:
        m = float(max(int(n_undiscovered), 0))
        return cls(m, 0.0, max(m - 1.0, 0.0), 0.0)


def _block(n: NDArray[np.int64], prob: FloatArray, n_t: int) -> tuple[float, float]:
    """(m, c) = (E_q[M], Σ_M q(M) M ln q(M)), q(M) ∝ P(N_t + M) / (N_t + M)."""
    q = prob / n
    q = q / q.sum()
    mm = (n - n_t).astype(np.float64)
    m = float((q * mm).sum())
    return m, float(-(mm * entr(q)).sum())  # entr(x) = −x ln x


#: Cell occupancies at which the after-discovery block is tabulated (interpolated between;
#: `remove_cell` caps p_c at 1/2).
P_GRID: tuple[float, ...] = (0.0, 0.025, 0.05, 0.1, 0.2, 0.35, 0.5)
#: Open cells above 1/2 (false alarms, mostly) join the grid with their own value, at most
#: this many (spread over their range), each removed from PB exactly.
MAX_HIGH = 6


def grid_weights(p: ArrayLike, grid: tuple[float, ...]) -> FloatArray:
    """(…, G) linear-interpolation weights of the occupancies `p` on `grid` (clipped)."""
    arr = np.asarray(p, dtype=np.float64)
    g = np.asarray(grid, dtype=np.float64)
    eye = np.eye(g.size)
    return np.stack([np.interp(arr, g, eye[i]) for i in range(g.size)], axis=-1)


def remove_cell(pb: ArrayLike, p_c: float) -> FloatArray:
    """PB of the other cells once a cell of occupancy p_c leaves: deconvolve Bernoulli(p_c).

    PB_{−c}(k) = (PB(k) − p_c PB_{−c}(k − 1)) / (1 − p_c), forward (a first-order recursive
    filter), stable for p_c <= 1/2 (each step damps earlier errors by p_c / (1 − p_c));
    p_c is capped there.
    """
    src = np.asarray(pb, dtype=np.float64)
    pc = min(max(float(p_c), 0.0), 0.5)
    return np.maximum(lfilter([1.0 / (1.0 - pc)], [1.0, pc / (1.0 - pc)], src), 0.0)


def undiscovered_mass(
    prior: CountPrior, p_open: ArrayLike, n_discovered: int, rho0: float, n_cells: int
) -> Undiscovered:
    """(C1) → (C3)–(C4): the block for the occupancy `p_open` of the cells without a
    discovered candidate, now and after one more discovery.

    A discovery in a cell of occupancy p_c removes that cell from PB (`remove_cell`) and
    adds one to N_t; `m_next`, `c_next` take p_c = p̄ = Σ p² / Σ p (where a discovery is
    expected), the grid `P_GRID` plus the open cells above 1/2 the rest (the planner
    interpolates per cell).
    """
    n_t = int(n_discovered)
    if prior.support.size == 1:  # the paper's eq. 10-12 (and assumed:K below N_t)
        return Undiscovered.point(prior.n_max - n_t)
    arr = np.asarray(p_open, dtype=np.float64)
    pb = poisson_binomial(arr, max(prior.n_max - n_t, 0))
    n, prob = count_posterior(prior, pb, n_t, rho0, n_cells)
    m, c = _block(n, prob, n_t)
    if prior.n_max <= n_t:
        return Undiscovered(m, c, 0.0, 0.0)
    total = float(arr.sum())
    p_bar = float((arr * arr).sum()) / total if total > 0 else 0.0
    high = np.unique(arr[arr > P_GRID[-1]])  # cells above 1/2: removed exactly, one by one
    if high.size > MAX_HIGH:
        high = high[np.linspace(0, high.size - 1, MAX_HIGH).round().astype(np.int64)]
    grid = (*P_GRID, *(float(v) for v in high))
    after = []
    for i, pc in enumerate((p_bar, *grid)):
        if i <= len(P_GRID):  # p̄ and the fixed grid: deconvolved (p capped at 1/2)
            pb_c = remove_cell(pb, pc)
        else:
            rest = arr.ravel().copy()
            rest[int(np.flatnonzero(rest == pc)[0])] = 0.0
            pb_c = poisson_binomial(rest, pb.size - 1)
        n1, prob1 = count_posterior(prior, pb_c, n_t + 1, rho0, n_cells)
        after.append(_block(n1, prob1, n_t + 1))
    (m1, c1), tab = after[0], after[1:]
    return Undiscovered(m, c, m1, c1, grid, tuple(g[0] for g in tab), tuple(g[1] for g in tab))


def count_weights(o: ArrayLike, n: NDArray[np.int64], p_sp: ArrayLike) -> FloatArray:
    """(C2): p(N | Z) ∝ P_sp(N) · (Σ_k o_k + N − N_t) / N for the odds o (N_t,)."""
    o_arr = np.asarray(o, dtype=np.float64)
    w = np.asarray(p_sp, dtype=np.float64) * (o_arr.sum() + (n - o_arr.size)) / n
    return w / w.sum()


def identity_posterior_mixture(o: ArrayLike, block: Undiscovered) -> tuple[FloatArray, float]:
    """(C3): π_j = o_j / (Σ o + m), π∅ = m / (Σ o + m) — eq. 10–11 for a point mass."""
    o_arr = np.asarray(o, dtype=np.float64)
    if o_arr.ndim != 1:
        raise BeliefError(f"odds must be a 1-D array, got shape {o_arr.shape}")
    if o_arr.size == 0:
        return np.zeros(0, dtype=np.float64), 1.0
    den = o_arr.sum() + block.m
    return o_arr / den, float(block.m / den)


def semantic_entropy_mixture(pi: ArrayLike, pi0: float, block: Undiscovered) -> float:
    """(C4) in bits: −Σ π log2 π − π∅ log2 π∅ + π∅ (log2 m − c / (m ln 2)); eq. 12 at c = 0.

    (π∅ (ln m − c/m) = π∅ (H(N | ∅) + E[ln M | ∅]) in nats.)"""
    p = np.asarray(pi, dtype=np.float64)
    h = float(entr(p).sum()) / _LN2
    if block.m > 0.0:
        p0 = float(pi0)
        h += float(entr(p0)) / _LN2 + p0 * (math.log2(block.m) - block.c / (block.m * _LN2))
    return h


def undiscovered_mass_batch(
    prior: CountPrior, pb: ArrayLike, n_discovered: ArrayLike, rho0: float, n_cells: int
) -> tuple[FloatArray, FloatArray]:
    """(m, c) of (C3)–(C4) per row: `pb` (S, K+1) Poisson-binomial rows, `n_discovered` (S,).

    Row s equals ``_block(*count_posterior(prior, pb[s], n_discovered[s], ...))`` — what a
    brute-force reference needs after sampling different discoveries per outcome.
    """
    pb_arr = np.asarray(pb, dtype=np.float64)
    n_t = np.asarray(n_discovered, dtype=np.int64)
    m = np.zeros(n_t.shape)
    c = np.zeros(n_t.shape)
    for d in np.unique(n_t):
        rows = np.flatnonzero(n_t == d)
        if prior.support.size == 1:
            m[rows] = max(prior.n_max - int(d), 0)
            continue
        keep = prior.support >= d
        if not keep.any():
            raise BeliefError(f"{d} discovered candidates exceed the count prior's support")
        n = prior.support[keep]
        nf = n.astype(np.float64)
        log_bin = _log_binomial(prior, rho0, n_cells)[keep]
        k = n - int(d)
        pk = np.where(k < pb_arr.shape[1], pb_arr[rows][:, np.minimum(k, pb_arr.shape[1] - 1)], 0.0)
        with np.errstate(divide="ignore"):
            logw = prior.log_prob[keep][None, :] + np.log(pk) - log_bin[None, :]
        w = np.exp(logw - logw.max(axis=1, keepdims=True))
        q = w / nf[None, :]
        q = q / q.sum(axis=1, keepdims=True)
        mm = k.astype(np.float64)[None, :]
        m[rows] = (q * mm).sum(axis=1)
        c[rows] = -(mm * entr(q)).sum(axis=1)
    return m, c
