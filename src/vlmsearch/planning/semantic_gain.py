"""Per-candidate semantic gain tables: the approximation of eq. 17 the EIG planner scores with.

I_sem(τ) = H^sem_t − E[H^sem_{t+H} | τ] with H^sem the eq. 12 identity entropy. The VLM
outcomes a path would produce are marginalized under the semantic observation model
(`belief.observation_model`): a future view falls in quality bin b with the model's bin
probability, the answer about attribute a is one of its representative distributions q for
(b, true value), fused with the bin's reliability weight exactly as eq. 7 fuses real answers.

**Query policy assumed** (the episode's, `vlmsearch.episode`): at every step, each candidate
the occupancy sensor *detects* in view (probability p_d) and the camera covers (Chebyshev
distance <= ``sensor.imaging_radius``, which may be shorter than the detection radius) is
queried once — except from a cell it was already queried from (unless
``requery_same_cell``). So the number of answers a path yields about a candidate is
Binomial(m, p_d), m = its *query opportunities*: the distinct path positions within the
imaging radius of it from which it was not queried before (every such step, under re-query).
That is the ``every`` policy; under another (``search.query_policy``) the per-answer tables
g count only the answers it would spend (`planning.query_policy`) before they are thinned.

**Approximation (per-candidate decomposition).** Exact marginalization is exponential in the
number of candidates a path sees. We use

    I_sem(τ) ≈ Σ_{known j} G_j(m_j(τ)) + Σ_{cells c without a known candidate} p_c · G_new(m_c(τ)),

* G_j(m) = Σ_k Bin(k; m, p_d) g_j(k), where g_j(k) is the expected eq. 12 drop when
  candidate j alone gets k more answers (its true attributes drawn from its own fused
  belief p_j^a, eq. 8), all other candidates held fixed. Looks are counted per candidate:
  the k-th answer is worth g_j(k) − g_j(k−1), which vanishes as the candidate's attributes
  become certain (g_j saturates at what identifying j can remove; the first answers about
  an ambiguous candidate may compound before they saturate);
* G_new(m) is the same for a candidate discovered in an unexplored cell: discovery turns one
  unit of the undiscovered mass N − N_t (odds 1) into a discovered candidate whose
  compatibility follows the *prior predictive*: with probability ρ = π(∅)/(N − N_t) it is the
  target (true described values d_a), otherwise a distractor with described values uniform
  over the non-matching combinations. That is how the undiscovered hypothesis gives
  discovery its value: every discovery thins π(∅), and may be the target;
* p_c is the occupancy belief of the cell (eq. 3).

Interactions between candidates seen on the same path are ignored (each gain against the
current posterior of the others); a revisit after a missed detection is no new opportunity.
Expectations over answers use S = 2048 Monte Carlo answer sequences with common random
numbers (Latin-hypercube uniforms drawn once per planner), true-value combinations
enumerated exactly (weighted by the belief) when there are at most 64; the odds samples are
histogrammed on a log-odds grid once per evidence state, so a plan evaluates eq. 12 once
per bin. Every path and step sees the same answer draws and the tables vary smoothly with
the belief. How close this is to the joint
expectation is measured against `semantic_eig.semantic_eig_reference`.

**Blur that grows with the viewing distance** (``blur.distance_slope`` s > 0, imaging radius
R_img >= 1; `planning.distance_blur`). The camera blurs a view from Chebyshev distance d at
min(1, b + s·d), b ~ U[low, high]. Each look's common-random-number quality quantile u picks
its bin through the cumulative ``bin_probs``; a look at distance d takes the quantile of
its blur instead, u' = clip(1 − (min(1, b(u) + s·d) − low)/(high − low), 0, 1) with b(u) =
low + (1 − u)(high − low) (U[0, 1]: u' = max(0, u − s·d)), so a far look lands in blurrier
bins (smaller reliability weights, worse answers), as the agent's quality-binned weights
will judge it. Looks are then counted in two classes per candidate, *near* (d = 0, from the
candidate's own cell) and *far* (1 <= d <= R_img), and the tables become 2-D:

    G_j(m_n, m_f) = Σ Bin(k_n; m_n, p_d) Bin(k_f; m_f, p_d) g_j(k_n, k_f),

g_j(k_n, k_f) the expected drop after k_n near answers (CRN looks 0..k_n − 1 at quantile u)
and k_f far ones (the next k_f looks at u'(u, R_img)); G_new(m_n, m_f) likewise for
discoveries, whose looks the path tree counts by distance too (`planning.tree`). Without
re-query a path gives a candidate at most one near look, so only k_n <= 1 is computed.
This is exact (to the approximations above) for R_img = 1, where every far look is at d = 1;
for R_img >= 2 a far look is valued at d = R_img, the worst case of the ring, so the planner
is pessimistic about looks at 1 <= d < R_img. It assumes ``bin_probs`` describe looks at d
= 0, i.e. a calibration split imaged at the base blur U[low, high] (as `study.targets`
renders it). With s = 0 (or R_img = 0) the 1-D tables above are used, bit for bit.

Entropy bookkeeping is `belief.identity`'s odds-sum form of eq. 12 (O(1) per changed odds,
`replace_odds`, `add_odds`); an uncertain count (`belief.count`) adds its block (m, c).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.count import Undiscovered
from vlmsearch.belief.identity import (
    add_odds,
    entropy_from_odds,
    log_fused_distribution,
    log_fused_value,
    odds_from_log_compatibility,
    odds_from_log_evidence,
    odds_sums,
    replace_odds,
)
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.belief.semantic import EPS_Q
from vlmsearch.errors import ConfigError
from vlmsearch.planning.distance_blur import DistanceBlur, look_pairs, pair_grid, pair_sums
from vlmsearch.planning.gain_sampling import (
    N_ODDS_BINS,
    CommonRandomNumbers,
    OddsHistogram,
    binomial_thinning,
    binomial_thinning_2d,
    histogram_odds,
    increments,
)
from vlmsearch.planning.semantic_state import (
    SemanticState,
    acceptable_values,
    normalize_targets,
    target_weights,
)
from vlmsearch.world.attributes import Target

if TYPE_CHECKING:  # the policy module builds on this one
    from vlmsearch.planning.query_policy import QueryPolicy

__all__ = [
    "MAX_ENUMERATED_COMBOS",
    "MAX_LISTED_COMBOS",
    "unrank_nonmatching",
]

FloatArray = NDArray[np.float64]


#: Truth combinations of the described attributes are enumerated exactly (weighted by the
#: belief) up to this many; beyond it they are sampled by inverse CDF.
MAX_ENUMERATED_COMBOS = 64
#: The combinations of the described values (Π_a K_a) are listed as an array up to this
#: many (every vocabulary of three families of up to 16 values); past it (5 families of 8
#: values: 32768, 8 x 8: 16.7 M) the new-candidate histograms draw the same combinations
#: without listing them (`unrank_nonmatching`, per-family draws of an acceptable one).
MAX_LISTED_COMBOS = 4096


def unrank_nonmatching(
    ranks: NDArray[np.int64], acceptable: Sequence[NDArray[np.bool_]]
) -> NDArray[np.int64]:
    """The combinations of rank `ranks` among those some family does not accept.

    Combinations run in `itertools.product` order (the last family fastest), the order
    `SemanticGainModel` lists them in, and `acceptable[i]` marks family i's acceptable
    values (a crisp description: one). A combination is non-matching when at least one of
    its values is not acceptable. Digit by digit: below a prefix whose values are all
    acceptable, Π K - Π acc of the suffix combinations are non-matching; below any other
    prefix all Π K are. Returns (len(ranks), families) value indices; exactly the rows
    ``others[ranks]`` of the listed array, without listing Π_a K_a combinations.
    """
    ks = [len(a) for a in acceptable]
    n_acc = [int(np.count_nonzero(a)) for a in acceptable]
    r = np.asarray(ranks, dtype=np.int64).copy()
    out = np.empty((r.size, len(ks)), dtype=np.int64)
    prefix_ok = np.ones(r.size, dtype=bool)
    for i, k in enumerate(ks):
        total = math.prod(ks[i + 1 :])
        accepted = math.prod(n_acc[i + 1 :])
        open_ = np.ones(r.size, dtype=bool)  # this family's value not chosen yet
        for v in range(k):
            count = np.where(prefix_ok & bool(acceptable[i][v]), total - accepted, total)
            take = open_ & (r < count)
            out[take, i] = v
            r = np.where(open_ & ~take, r - count, r)
            open_ &= ~take
        prefix_ok &= np.asarray(acceptable[i], dtype=bool)[out[:, i]]
    return out


@dataclass
class SemanticGainModel:
    """Per-candidate semantic gain tables (the approximation above) for one description.

    Holds the observation-model arrays of the described attributes, the common random
    numbers, and a cache of hypothetical-odds histograms per candidate evidence state, so a
    plan step only resamples candidates whose evidence changed; the per-step cost is one
    entropy evaluation per (candidate, look count, occupied histogram bin).

    With `distance` (a `DistanceBlur`), looks are counted as (near, far) pairs, at most
    `near_max` near ones, and the tables are 2-D (see the module docstring).
    """

    model: SemanticObservationModel
    attributes: tuple[str, ...]
    targets: tuple[Target, ...]
    k_max: int
    crn: CommonRandomNumbers
    distance: DistanceBlur | None = None
    near_max: int | None = None
    _cum_inc: tuple[FloatArray, ...] = field(init=False, repr=False)
    #: the combinations of the described values, listed when at most `MAX_LISTED_COMBOS`
    _combos: NDArray[np.int64] | None = field(init=False, repr=False)
    _n_combos: int = field(init=False, repr=False, default=0)
    _pairs: NDArray[np.int64] | None = field(init=False, repr=False, default=None)
    _grid: NDArray[np.int64] | None = field(init=False, repr=False, default=None)
    _new: OddsHistogram = field(init=False, repr=False)
    _cache: dict[bytes, OddsHistogram] = field(init=False, repr=False, default_factory=dict)
    _stacked: tuple[tuple[bytes, ...], OddsHistogram] | None = field(
        init=False, repr=False, default=None
    )
    #: the last `gains_by_answers` (its inputs, its read-only tables): between two VLM
    #: answers the state does not change and a plan reuses them (the same numbers)
    _last_gains: tuple[tuple[object, ...], tuple[FloatArray, FloatArray]] | None = field(
        init=False, repr=False, default=None
    )
    #: the last `thin` (its input arrays, by identity, and p_d; its read-only tables)
    _last_thin: tuple[object, ...] | None = field(init=False, repr=False, default=None)

    @classmethod
    def create(
        cls,
        model: SemanticObservationModel,
        attributes: Sequence[str],
        targets: Sequence[Target],
        k_max: int,
        rng: np.random.Generator,
        n_samples: int = 2048,
        distance: DistanceBlur | None = None,
        near_max: int | None = None,
    ) -> SemanticGainModel:
        """Draw the common random numbers (`n_samples` answer sequences) and build the model.

        `distance` counts looks by viewing distance (near, far); `near_max` caps the near
        looks a path can give one candidate (1 without re-query from a cell; None: k_max).
        """
        if n_samples < 2 or k_max < 1:
            raise ConfigError("semantic EIG needs n_samples >= 2 and k_max >= 1")
        crn = CommonRandomNumbers.draw(rng, n_samples, k_max, len(attributes))
        return cls(
            model,
            tuple(attributes),
            normalize_targets(targets),
            int(k_max),
            crn,
            distance,
            None if near_max is None else int(near_max),
        )

    def __post_init__(self) -> None:
        near_max = self.k_max if self.near_max is None else min(self.near_max, self.k_max)
        self._pairs = None if self.distance is None else look_pairs(self.k_max, near_max)
        self._grid = None if self.distance is None else pair_grid(self.k_max, near_max)
        cum = []
        for i, name in enumerate(self.attributes):
            am = self.model[name]
            cum_bins = np.cumsum(am.bin_probs)
            s = np.minimum(
                (self.crn.answer[:, :, i] * am.n_samples).astype(np.int64), am.n_samples - 1
            )
            wlogq = am.weights[:, None, None, None] * np.log(np.maximum(am.answers, EPS_Q))
            inc = increments(wlogq, cum_bins, s, self.crn.quality)
            if self.distance is None or self._pairs is None:
                summed = np.cumsum(inc, axis=1)
            else:  # looks 0..k_n-1 near (quantile u), the next k_f far (u'(u, R_img))
                far_q = self.distance.quantile(self.crn.quality, self.distance.far)
                summed = pair_sums(inc, increments(wlogq, cum_bins, s, far_q), self._pairs)
            # stored value-major, (K_values, K_true, S, columns), for contiguous per-value gathers
            cum.append(np.ascontiguousarray(summed.transpose(3, 2, 0, 1)))
        self._cum_inc = tuple(cum)
        ks = [len(self.model[a].values) for a in self.attributes]
        self._n_combos = math.prod(ks)
        self._combos = (
            np.array(list(itertools.product(*(range(k) for k in ks))), dtype=np.int64)
            if self._n_combos <= MAX_LISTED_COMBOS
            else None
        )
        self._cache = {}
        self._stacked = None
        self._last_gains = None
        self._last_thin = None
        self._new = self._new_candidate()

    @property
    def n_samples(self) -> int:
        return int(self.crn.quality.shape[0])

    @property
    def n_columns(self) -> int:
        """Hypothetical look counts per candidate: k = 1..k_max, or the (near, far) pairs."""
        return self.k_max if self._pairs is None else len(self._pairs)

    # -- hypothetical odds after k looks ------------------------------------------------

    def _odds(
        self,
        lam: Sequence[FloatArray],
        truth: NDArray[np.int64],
        answer: NDArray[np.int64],
    ) -> FloatArray:
        """Odds after 0..k_max answers: lam[i] (J, K_a), truth (J, M, A), answer (M,) CRN rows.

        Returns (J, M, n_columns + 1); column 0 is the current odds.
        """
        log_mu: FloatArray | float = 0.0
        for i, d in enumerate(self.targets):
            l0 = np.asarray(lam[i], dtype=np.float64)  # (J, K)
            table = self._cum_inc[i]  # (K_values, K_true, S, columns), C-contiguous
            k_true, s = table.shape[1], table.shape[2]
            # row t·S + s of the (K_true·S, columns) view is table[v][t, s]: one take along
            # the rows gathers what table[v][truth, answer] does, the same numbers, faster
            rows = table.reshape(table.shape[0], k_true * s, table.shape[3])
            flat = truth[:, :, i] * s + answer[None, :]
            # Λ' for every value v after 1..k_max answers: (J, M, k_max) each
            vals = [rows[v].take(flat, axis=0) + l0[:, v, None, None] for v in range(len(table))]
            log_mu = log_mu + log_fused_value(vals, d)  # eq. 8, ln p(d_a) per outcome
        after = odds_from_log_compatibility(log_mu)  # eq. 9-10
        now = odds_from_log_evidence(lam, self.targets)  # (J,)
        j, m = truth.shape[:2]
        return np.concatenate([np.broadcast_to(now[:, None, None], (j, m, 1)), after], axis=2)

    def _design(
        self, probs: Sequence[FloatArray]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """Truth design for J candidates with per-attribute truth probabilities probs[i] (J, K_a).

        Up to `MAX_ENUMERATED_COMBOS` combinations: every combination, weighted by Π p, each
        with the same M/C answer sequences; beyond: inverse-CDF samples, one per answer row.
        Returns truth (J, M', A), answer rows (M',), weights (J, M') summing to 1 per row.
        """
        j = probs[0].shape[0]
        n_c = self._n_combos
        if n_c <= MAX_ENUMERATED_COMBOS and self._combos is not None:
            per = max(self.n_samples // n_c, 1)
            w_combo = np.ones((j, n_c))
            for i, p in enumerate(probs):
                w_combo = w_combo * p[:, self._combos[:, i]]
            truth = np.broadcast_to(
                np.repeat(self._combos, per, axis=0)[None], (j, n_c * per, len(probs))
            )
            answer = np.tile(np.arange(per), n_c)
            weights = np.repeat(w_combo, per, axis=1) / per
            return truth, answer, weights / weights.sum(axis=1, keepdims=True)
        m = self.n_samples
        truth = np.empty((j, m, len(probs)), dtype=np.int64)
        for i, p in enumerate(probs):
            cdf = np.cumsum(p, axis=1)
            truth[:, :, i] = (cdf[:, None, :-1] < self.crn.truth[None, :, i, None]).sum(axis=2)
        return truth, np.arange(m), np.full((j, m), 1.0 / m)

    def known_histograms(self, lam_rows: Sequence[FloatArray]) -> OddsHistogram:
        """Odds histograms (J, n_columns + 1, bins) for Λ rows `lam_rows[i]`, (J, K_a).

        True values follow each candidate's own fused belief (eq. 8). Cached per evidence state.
        """
        lam = [np.asarray(a, dtype=np.float64) for a in lam_rows]
        j = lam[0].shape[0] if lam else 0
        keys = [b"".join(a[r].tobytes() for a in lam) for r in range(j)]
        missing = [r for r in range(j) if keys[r] not in self._cache]
        if missing:
            rows = np.asarray(missing)
            sub = [a[rows] for a in lam]
            probs = [np.exp(log_fused_distribution(a)) for a in sub]  # eq. 8
            truth, answer, weights = self._design(probs)
            hist = histogram_odds(self._odds(sub, truth, answer), weights)
            if len(self._cache) > 4096:
                self._cache.clear()
            for n, r in enumerate(missing):
                self._cache[keys[r]] = OddsHistogram(hist.weight[n], hist.odds[n], hist.olo[n])
        stacked_key = tuple(keys)
        if self._stacked is not None and self._stacked[0] == stacked_key:
            return self._stacked[1]
        parts = [self._cache[k] for k in keys]
        shape = (0, self.n_columns + 1, N_ODDS_BINS)
        out = OddsHistogram(
            np.stack([h.weight for h in parts]) if parts else np.zeros(shape),
            np.stack([h.odds for h in parts]) if parts else np.zeros(shape),
            np.stack([h.olo for h in parts]) if parts else np.zeros(shape),
        )
        self._stacked = (stacked_key, out)
        return out

    def _new_candidate(self) -> OddsHistogram:
        """Histograms (2, n_columns + 1, bins) of a just-discovered candidate: [target, distractor].

        Its evidence starts at Λ = 0; as the target its described values are d_a, as a
        distractor uniform over the combinations that differ from the description somewhere.
        """
        ks = [len(self.model[a].values) for a in self.attributes]
        zeros = [np.zeros((1, k)) for k in ks]
        m = self.n_samples
        if all(isinstance(t, int) for t in self.targets):  # crisp: the one target combination
            target = np.broadcast_to(np.asarray(self.targets)[None, None, :], (1, m, len(ks)))
            t_hist = histogram_odds(
                self._odds(zeros, target, np.arange(m)), np.full((1, m), 1.0 / m)
            )
        elif self._combos is not None:  # weighted: every acceptable combination (∝ Π D_a)
            match = target_weights(self._combos, self.targets)
            ok = np.flatnonzero(match > 0.0)
            per = max(m // len(ok), 1)
            t_w = np.repeat(match[ok] / match[ok].sum(), per) / per
            t_hist = histogram_odds(
                self._odds(
                    zeros,
                    np.repeat(self._combos[ok], per, axis=0)[None],
                    np.tile(np.arange(per), len(ok)),
                ),
                t_w[None],
            )
        else:  # too many to list: Π D_a is a product, so each family is drawn on its own
            truth = np.empty((1, m, len(ks)), dtype=np.int64)
            for i, t in enumerate(self.targets):
                if isinstance(t, int):
                    truth[0, :, i] = t
                else:
                    cdf = np.cumsum(np.asarray(t, dtype=np.float64) / math.fsum(t))
                    truth[0, :, i] = (cdf[None, :-1] < self.crn.truth[:, i, None]).sum(axis=1)
            t_hist = histogram_odds(
                self._odds(zeros, truth, np.arange(m)), np.full((1, m), 1.0 / m)
            )
        acceptable = acceptable_values(ks, self.targets)
        n_others = self._n_combos - math.prod(int(np.count_nonzero(a)) for a in acceptable)
        if n_others == 0:  # every combination matches: a new candidate always matches
            d_hist = t_hist
        elif n_others <= MAX_ENUMERATED_COMBOS:
            others = unrank_nonmatching(np.arange(n_others), acceptable)
            per = max(m // n_others, 1)
            truth = np.repeat(others, per, axis=0)[None]
            answer = np.tile(np.arange(per), n_others)
            w = np.full((1, len(answer)), 1.0 / len(answer))
            d_hist = histogram_odds(self._odds(zeros, truth, answer), w)
        else:
            pick = np.minimum((self.crn.combo * n_others).astype(np.int64), n_others - 1)
            d_hist = histogram_odds(
                self._odds(zeros, unrank_nonmatching(pick, acceptable)[None], np.arange(m)),
                np.full((1, m), 1.0 / m),
            )
        return OddsHistogram(
            np.concatenate([t_hist.weight, d_hist.weight]),
            np.concatenate([t_hist.odds, d_hist.odds]),
            np.concatenate([t_hist.olo, d_hist.olo]),
        )

    # -- gain tables ----------------------------------------------------------------------

    def gains_by_answers(self, state: SemanticState) -> tuple[FloatArray, FloatArray]:
        """(g_known (N_t, k_max+1), g_new (k_max+1,)): expected eq. 12 drop after k answers.

        g_known[j, k]: candidate j alone gets k more answers (others fixed); g_new[k]: one
        undiscovered candidate is discovered and gets k answers (prior predictive mixture of
        target, probability ρ = π(∅)/(N − N_t) = 1/Z — uncertain count: 1/(Z − m + m_next
        + 1) — and distractor). With a distance model both are indexed by (k_near, k_far):
        (N_t, k_max+1, k_max+1) and (k_max+1, k_max+1), impossible counts holding clipped ones.

        The last state's tables are kept (read-only): a plan between two VLM answers reads the
        same numbers without recomputing them (most steps of a long episode ask nothing).
        """
        key = (
            state.n_discovered,
            normalize_targets(state.targets),
            state.n_total,
            state.undiscovered,
            tuple((a.shape, np.asarray(a, dtype=np.float64).tobytes()) for a in state.log_evidence),
        )
        if self._last_gains is not None and self._last_gains[0] == key:
            return self._last_gains[1]
        out = self._gains_by_answers(state)
        for a in out:
            a.flags.writeable = False
        self._last_gains = (key, out)
        return out

    def _gains_by_answers(self, state: SemanticState) -> tuple[FloatArray, FloatArray]:
        """`gains_by_answers` without its one-entry cache."""
        o = state.odds()
        z, y = odds_sums(o, state.n_total)
        block = state.undiscovered
        if block is not None:  # (C3)-(C4): the mass m and correction c replace N − N_t and 0
            z, y = float(o.sum()) + block.m, y + block.c
        h_now = float(entropy_from_odds(z, y))
        if state.n_discovered:
            hist = self.known_histograms(state.log_evidence)
            # candidate j's odds o_j -> each bin's mean odds (and mean o ln o), O(1) per bin
            h_after = entropy_from_odds(*replace_odds(z, y, o, hist.odds, hist.olo))
            g_known = h_now - (hist.weight * h_after).sum(axis=2)
            g_known[:, 0] = 0.0
        else:
            g_known = np.zeros((0, self.n_columns + 1))
        if block is not None:  # a discovery moves (m, c) to (m_next, c_next)
            g_new = self._count_new_gain(h_now, z, y, block, block.m_next, block.c_next)
        elif state.n_total - state.n_discovered <= 0:
            g_new = np.zeros(self.n_columns + 1)
        else:
            rho = 1.0 / z
            new = self._new
            h_after = entropy_from_odds(*add_odds(z, y, new.odds, new.olo))
            e = (new.weight * h_after).sum(axis=2)  # (2, columns + 1)
            g_new = h_now - (rho * e[0] + (1.0 - rho) * e[1])
            g_new[0] = 0.0
        if self._grid is not None:  # columns -> (k_near, k_far)
            return g_known[:, self._grid], g_new[self._grid]
        return g_known, g_new

    def decision_by_answers(self, state: SemanticState) -> tuple[FloatArray, FloatArray]:
        """(v_known (N_t, k_max+1), v_new (k_max+1,)): expected rise of max_i π_i after k answers.

        max_i π_i over the discovered candidates is the posterior probability that declaring
        the argmax now (eq. 19) is right, the quantity the stop rule (eq. 18) compares with η;
        its expected rise after an answer is the answer's value of information for that
        decision (0-1 loss: the expected drop of the probability of declaring wrongly). With
        odds o (eq. 10) and Z = Σ o + (N − N_t), π_i = o_i / Z; when candidate j's odds become
        o'_j, max π = max(o'_j, max_{i≠j} o_i) / (Z − o_j + o'_j), averaged over the same
        odds histograms as `gains_by_answers` (each bin at its mean odds). v_new: an
        undiscovered object is discovered (one unit of the undiscovered mass, odds 1, becomes
        its odds) and gets k answers, target with probability 1/Z. Shapes and the (k_near,
        k_far) indexing under a distance model as `gains_by_answers`; column 0 is 0. An
        uncertain count (`belief.count`) replaces N − N_t by its mass m (its discovery value
        is not modelled: v_new = 0 there; `decisive`'s ``discover`` asks about new objects).
        """
        o = state.odds()
        block = state.undiscovered
        z = float(o.sum()) + (block.m if block is not None else state.n_total - len(o))
        top = float(o.max()) if len(o) else 0.0
        now = top / z if z > 0 else 0.0
        cols = self.n_columns + 1
        if len(o):
            hist = self.known_histograms(state.log_evidence)
            j_top = int(np.argmax(o))
            second = float(np.max(np.delete(o, j_top))) if len(o) > 1 else 0.0
            others = np.full(len(o), top)
            others[j_top] = second  # the best of the other candidates
            after = np.maximum(hist.odds, others[:, None, None]) / (
                z - o[:, None, None] + hist.odds
            )
            v_known = (hist.weight * after).sum(axis=2) - now
            v_known[:, 0] = 0.0
        else:
            v_known = np.zeros((0, cols))
        v_new = np.zeros(cols)
        if block is None and state.n_total - len(o) > 0:
            new = self._new
            after = np.maximum(new.odds, top) / (z - 1.0 + new.odds)  # (2, cols, bins)
            e = (new.weight * after).sum(axis=2)
            rho = 1.0 / z
            v_new = rho * e[0] + (1.0 - rho) * e[1] - now
            v_new[0] = 0.0
        if self._grid is not None:
            return v_known[:, self._grid], v_new[self._grid]
        return v_known, v_new

    def _count_new_gain(
        self, h_now: float, z: float, y: float, block: Undiscovered, m1: float, c1: float
    ) -> FloatArray:
        """G_new per answer count under an uncertain count: the block becomes (m1, c1)."""
        g_new = np.zeros(self.n_columns + 1)  # (`new_gains_by_cell_p`: the rows on a grid)
        if block.possible:
            z1, y1 = z - block.m + m1, y - block.c + c1
            rho = 1.0 / (z1 + 1.0)  # a neutral discovery's posterior of being the target
            new = self._new
            h_after = entropy_from_odds(z1 + new.odds, y1 + new.olo)
            e = (new.weight * h_after).sum(axis=2)
            g_new = h_now - (rho * e[0] + (1.0 - rho) * e[1])
            g_new[0] = 0.0
        return g_new

    def new_gains_by_cell_p(self, state: SemanticState) -> FloatArray | None:
        """Uncertain count: g_new rows (G, ...) for a discovery at occupancy p_grid[i]."""
        block = state.undiscovered
        if block is None or not block.p_grid:
            return None
        o = state.odds()
        z = float(o.sum()) + block.m
        y = odds_sums(o, state.n_total)[1] + block.c
        h_now = float(entropy_from_odds(z, y))
        if not block.possible:
            rows = np.zeros((len(block.p_grid), self.n_columns + 1))
        else:  # every grid occupancy at once: (G, 2, columns + 1, bins)
            z1 = z - block.m + np.asarray(block.m_grid)
            y1 = y - block.c + np.asarray(block.c_grid)
            new = self._new
            h_after = entropy_from_odds(
                z1[:, None, None, None] + new.odds, y1[:, None, None, None] + new.olo
            )
            e = (new.weight * h_after).sum(axis=3)
            rho = (1.0 / (z1 + 1.0))[:, None]
            rows = h_now - (rho * e[:, 0] + (1.0 - rho) * e[:, 1])
            rows[:, 0] = 0.0
        return rows if self._grid is None else rows[:, self._grid]

    def tables(
        self, state: SemanticState, p_detect: float, policy: QueryPolicy | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """(G_known (N_t, k_max+1), G_new (k_max+1,)) per query opportunity m (thinned).

        With a distance model: (N_t, k_max+1, k_max+1) and (k_max+1, k_max+1) over (m_near,
        m_far) opportunities, each thinned by p_d independently. With a query `policy`, the
        per-answer tables count only the answers it would spend (`QueryPolicy.truncate`).
        """
        g_known, g_new = self.gains_by_answers(state)
        if policy is not None:
            split = self._grid is not None
            g_known = policy.truncate(g_known, split)
            g_new = policy.truncate(g_new, split, discovery=True)
        return self.thin(g_known, g_new, p_detect)

    def thin(
        self, g_known: FloatArray, g_new: FloatArray, p_detect: float
    ) -> tuple[FloatArray, FloatArray]:
        """Per-answer tables (`gains_by_answers`) → per query opportunity (binomial thinning).

        The last result is kept (read-only) for the same input arrays — the read-only tables
        `gains_by_answers` returns between two answers — and the same p_d."""
        last = self._last_thin
        if last is not None and last[0] is g_known and last[1] is g_new and last[2] == p_detect:
            return last[3]  # type: ignore[return-value]
        if self._grid is not None:
            out = binomial_thinning_2d(g_known, p_detect), binomial_thinning_2d(g_new, p_detect)
        else:
            out = binomial_thinning(g_known, p_detect), binomial_thinning(g_new, p_detect)
        if not (g_known.flags.writeable or g_new.flags.writeable):  # inputs that cannot change
            for a in out:
                a.flags.writeable = False
            self._last_thin = (g_known, g_new, float(p_detect), out)
        return out
