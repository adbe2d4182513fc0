"""Query policies: which camera views the agent sends to its VLM, and how the planner counts them.

A policy is named by a spec in ``search.query_policy`` (registry `QUERY_POLICIES`, entry-point
group ``vlmsearch.query_policies``):

- ``every`` — the paper's rule and the default: every view the camera delivers is queried;
- ``selective:tau=T`` — query a view only when one more answer about its object is expected
  to lower the eq. 12 identity entropy by at least T bits (T = 0 is ``every``);
  ``selective:tau=T:discover=true`` asks about every object not discovered yet regardless
  (its later answers face the threshold);
- ``decisive:tau=T`` — query a view only when one more answer is expected to raise the
  declaration's probability of being right, max π (eq. 18–19), by at least T: a
  decision-aware value of information (`next_look_decision_values`); the first view of an
  object not discovered yet is always asked (``discover=false`` judges it too);
- ``budget:k=K`` — at most K queries per step, given to the views of largest expected gain;
- ``cost:bits_per_1k_tokens=C`` — ``selective`` at T = C · (tokens per query) / 1000, the
  tokens per query being the backend's own running account (prompt + completion tokens
  per query so far); before the first answer every view is queried.

**The gain of a view** (`next_look_gains`) is the per-look quantity the semantic EIG is made
of (`planning.semantic_gain`), read from a `SemanticGainModel` on the agent's current
beliefs: g_j(1) − g_j(0) = g_j(1) for a known candidate j (the expected drop of eq. 12
after one more answer, its true values drawn from its own fused belief, the answer's quality
from the observation model's bin probabilities), and g_new(1) for an object not discovered
yet (discovery value: target with probability π(∅)/(N − N_t), else a distractor). With
distance blur the look's class picks the table: g(1, 0) for a view from the object's own
cell, g(0, 1) for one from 1 <= d <= R_img. All views of a step are judged against the
beliefs before that step's answers. The agent's gain model has its own common random
numbers (S = 2048 answer sequences, k_max = 1), spawned from the planner's stream without
drawing from it, so its estimates and the planner's differ only by Monte Carlo noise.

**Why ``discover``.** Eq. 12 is not a measure of progress towards the stopping rule: when
most of π sits on the undiscovered hypothesis (all but one object discovered, none like
the description: π(∅) → 1), H^sem is already small, and discovering the last object —
most likely the target — raises it in expectation, since one answer identifies it only
tentatively; g_new(k) is then negative for every k, the threshold refuses the views of the
target, and the search stalls at T_max (docs/querying.md measures it). With ``discover``
the first answer about a new object is always taken (the planner's discovery table is
truncated from its second answer on).

**The decision value of a view** (`next_look_decision_values`, ``decisive``) is read from
the same model: the expected rise of max_i π_i after one more answer about the object
(`SemanticGainModel.decision_by_answers`). Entropy counts every bit alike; the stop rule
only cares whether the leader's π moves. An answer about a candidate already ruled out
(π_j ≈ 0) or one so blurred that its weight is tiny cannot move it and is not asked, while
an answer about the leader or a close contender is. Like eq. 12's expected drop it can be
negative: the tempered, calibrated fusion of eq. 7 is not a Bayesian martingale, so an
answer may be expected to lower max π (docs/querying.md measures one such state).

**A view not queried** fuses nothing, and its viewpoint counts as used (as a failed answer's
does): the camera does not image an object again from a robot cell it already imaged it
from. The robot may still ask about it from that cell later: a threshold policy
(``selective``, ``cost``) keeps the skipped view (`keeps_skipped`) and judges it again, with
the new views, at every later step — a candidate that looked like a distractor may become
worth a look once the others are ruled out, and its cell's viewpoints may be spent by
then. ``budget`` drops the views it does not take (keeping them would only delay the
queries). Under ``search.requery_same_cell`` nothing is kept: the camera images the object
again at every step. The planner does not value kept views (asking about one needs no
move, so it adds the same to every path, up to interactions between candidates).

**The planner counts only the looks the policy would spend** (`QueryPolicy.truncate`, on the
per-answer tables before binomial thinning; `budget_losses`):

- ``selective``: a candidate's k-th answer is taken only while the expected marginal gain
  g_j(k) − g_j(k−1) >= T, so g_j is held at g_j(k*) beyond the first k* whose next marginal
  falls below T (a candidate whose first look is worth < T contributes nothing); the
  discovery table likewise (from its second answer on with ``discover``). Once the policy
  declines a look, the belief it judged by does not change, so the decline repeats:
  truncation is what the agent does, except that the agent judges by the realized beliefs
  and the planner by their expectation (and a kept view may be asked about later). With
  distance blur, (near, far) answers are taken far first (a path approaching an object
  images it from a distance before standing on it): far ones while g(0, k_f) grows by
  >= T, then near ones while g(k_n, a_f) does.
- ``budget``: at most K looks per step. The path tree sums gains per cell, so the cap is
  modelled by a per-position correction: at every new position of a path, the expected
  value of the looks the cap would drop, each look valued at its first-look gain g(1)
  (present with probability p_d for a known candidate whose viewpoint is unused, p_c · p_d
  for a possible discovery), looks taken in decreasing value (`budget_losses`), is
  subtracted. It is exact for a position whose objects have not been seen earlier on the
  path; a later look's true marginal (g(k+1) − g(k)) may be smaller than the g(1) it is
  valued at, so the planner is then a little pessimistic.
- ``decisive``: every look is counted, as under ``every`` (the planner's semantic EIG
  already gives little to the looks it declines: a candidate whose answer cannot move max π
  has little identity entropy left to remove); so its paths may include a look the agent
  then does not ask for.
- ``every``, ``selective:tau=0`` and ``cost`` before its first answer: nothing changes (bit
  for bit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.config import MAX_BUDGET_K, BlurConfig
from vlmsearch.errors import ConfigError
from vlmsearch.numerics import argsort_desc, quantize
from vlmsearch.planning.distance_blur import DistanceBlur
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.registry import Registry, format_spec, parse_spec
from vlmsearch.world.attributes import Target
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import footprint_offsets

__all__ = [
    "LOOK_SAMPLES",
    "MAX_LOOKAHEAD",
    "QUERY_POLICIES",
    "Budget",
    "CostAware",
    "Decisive",
    "EveryView",
    "QueryPolicy",
    "Selective",
    "best_per_answer",
    "budget_losses",
    "budget_window_losses",
    "first_look",
    "look_gain_model",
    "make_query_policy",
    "next_look_decision_values",
    "next_look_gains",
    "query_policy_names",
    "truncate_gains",
]

FloatArray = NDArray[np.float64]

#: Answer sequences of the agent's own next-look gain model (as the planner's default).
LOOK_SAMPLES = 2048

#: Most answers `decisive` looks ahead (`lookahead`).
MAX_LOOKAHEAD = 8


class QueryPolicy(Protocol):
    """Which of a step's views to query (agent) and which looks a path spends (planner)."""

    name: str
    #: At most this many queries per step (None: no cap).
    per_step: int | None
    #: Whether a skipped view is kept and judged again at later steps (threshold policies).
    keeps_skipped: bool

    def wants_gains(self, n_views: int) -> bool:
        """Whether `select` needs the views' expected gains when `n_views` are offered."""
        ...

    def select(
        self, gains: FloatArray, discovery: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        """Which of the offered views to query, from their expected gains (bits);
        `discovery` marks views of objects not discovered yet (that may still be)."""
        ...

    def truncate(self, g: FloatArray, by_distance: bool, discovery: bool = False) -> FloatArray:
        """Per-answer gain tables g[..., k] (or g[..., k_n, k_f]) counting spent looks only
        (`discovery`: the table of a candidate yet to be discovered, g_new)."""
        ...

    def resolved(self, tokens_per_query: float | None) -> QueryPolicy:
        """The policy in force given the backend's tokens per query so far (None: unknown)."""
        ...

    def get_params(self) -> dict[str, Any]: ...


#: Query policies by name (entry-point group ``vlmsearch.query_policies``).
QUERY_POLICIES: Registry[Any] = Registry("query policy", "vlmsearch.query_policies")


def _finite_nonneg(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) or x < 0:
        raise ConfigError(f"{what} must be a finite number >= 0, got {x!r}")
    return float(x)


class _Policy:
    """Defaults: query every view, count every look."""

    name = ""
    per_step: int | None = None
    keeps_skipped = False

    def wants_gains(self, n_views: int) -> bool:
        return False

    def select(
        self, gains: FloatArray, discovery: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        return np.ones(np.shape(gains), dtype=bool)

    def truncate(self, g: FloatArray, by_distance: bool, discovery: bool = False) -> FloatArray:
        return g

    def resolved(self, tokens_per_query: float | None) -> QueryPolicy:
        return self  # type: ignore[return-value]

    def get_params(self) -> dict[str, Any]:
        return {}

    @property
    def spec(self) -> str:
        return format_spec(self.name, self.get_params())

    def __repr__(self) -> str:
        return f"<query policy {self.spec}>"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Policy) and (self.name, self.get_params()) == (
            other.name,
            other.get_params(),
        )

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.get_params().items())))


@QUERY_POLICIES.register("every")
class EveryView(_Policy):
    """Every view the camera delivers is queried (the paper's policy)."""

    name = "every"


@QUERY_POLICIES.register("selective")
class Selective(_Policy):
    """Query a view when one more answer is expected to remove >= `tau` bits of eq. 12.

    `discover`: always ask about an object not discovered yet (its first answer is free of
    the threshold; later ones are not) — see the module docstring for why that matters.
    """

    name = "selective"
    spec_positional = ("tau",)
    keeps_skipped = True

    def __init__(self, tau: float = 0.03, discover: bool = False) -> None:
        self.tau = _finite_nonneg(tau, "selective: tau")
        if not isinstance(discover, bool):
            raise ConfigError(f"selective: discover must be true or false, got {discover!r}")
        self.discover = discover

    def wants_gains(self, n_views: int) -> bool:
        return self.tau > 0 and n_views > 0

    def select(
        self, gains: FloatArray, discovery: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        g = np.asarray(gains, dtype=np.float64)
        if self.tau <= 0:  # a gain estimate may dip below 0 (MC noise, w < 1): T = 0 is every
            return np.ones(g.shape, dtype=bool)
        keep = g >= self.tau
        if self.discover and discovery is not None:
            keep |= np.asarray(discovery, dtype=bool)
        return keep

    def truncate(self, g: FloatArray, by_distance: bool, discovery: bool = False) -> FloatArray:
        if self.tau <= 0:
            return g
        return truncate_gains(g, self.tau, by_distance, first_free=discovery and self.discover)

    def get_params(self) -> dict[str, Any]:
        return {"tau": self.tau, **({"discover": True} if self.discover else {})}


@QUERY_POLICIES.register("decisive")
class Decisive(_Policy):
    """Query a view when one more answer is expected to raise max π by >= `tau` (the
    declaration's chance of being right, eq. 18–19; `next_look_decision_values`).

    `discover` (default true): the first answer about an object not discovered yet is
    always asked (its later ones face the threshold); false judges it by its value too.
    `lookahead` K: a look is valued by the best mean rise per answer of the next up to K
    answers it starts (`best_per_answer`; 1: this answer alone).
    """

    name = "decisive"
    spec_positional = ("tau",)
    keeps_skipped = True
    value = "decision"

    def __init__(self, tau: float = 0.002, discover: bool = True, lookahead: int = 1) -> None:
        self.tau = _finite_nonneg(tau, "decisive: tau")
        if not isinstance(discover, bool):
            raise ConfigError(f"decisive: discover must be true or false, got {discover!r}")
        self.discover = discover
        bad = isinstance(lookahead, bool) or not isinstance(lookahead, int)
        if bad or not 1 <= lookahead <= MAX_LOOKAHEAD:
            raise ConfigError(
                f"decisive: lookahead must be an integer in [1, {MAX_LOOKAHEAD}], got {lookahead!r}"
            )
        self.lookahead = int(lookahead)

    def wants_gains(self, n_views: int) -> bool:
        return self.tau > 0 and n_views > 0

    def select(
        self, gains: FloatArray, discovery: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        v = np.asarray(gains, dtype=np.float64)
        if self.tau <= 0:
            return np.ones(v.shape, dtype=bool)
        keep = v >= self.tau
        if self.discover and discovery is not None:
            keep |= np.asarray(discovery, dtype=bool)
        return keep

    def get_params(self) -> dict[str, Any]:
        extra: dict[str, Any] = {} if self.discover else {"discover": False}
        if self.lookahead != 1:
            extra["lookahead"] = self.lookahead
        return {"tau": self.tau, **extra}


@QUERY_POLICIES.register("budget")
class Budget(_Policy):
    """At most `k` queries per step, to the views of largest expected gain (ties: view order)."""

    name = "budget"
    spec_positional = ("k",)

    def __init__(self, k: int = 1) -> None:
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ConfigError(f"budget: k must be an integer >= 1, got {k!r}")
        if k > MAX_BUDGET_K:  # more looks than any step offers: a typo, not a cap
            raise ConfigError(f"budget: k must be at most {MAX_BUDGET_K}, got {k:.6g}")
        self.k = int(k)
        self.per_step = self.k

    def wants_gains(self, n_views: int) -> bool:
        return n_views > self.k

    def select(
        self, gains: FloatArray, discovery: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        g = np.asarray(gains, dtype=np.float64)
        keep = np.zeros(g.shape, dtype=bool)
        keep[argsort_desc(g)[: self.k]] = True  # quantized, ties by index (`numerics`)
        return keep

    def get_params(self) -> dict[str, Any]:
        return {"k": self.k}


@QUERY_POLICIES.register("cost")
class CostAware(_Policy):
    """`selective` at τ = C · tokens per query / 1000: at least C bits per 1000 tokens spent."""

    name = "cost"
    spec_positional = ("bits_per_1k_tokens",)

    def __init__(self, bits_per_1k_tokens: float = 0.01, discover: bool = False) -> None:
        self.bits_per_1k_tokens = _finite_nonneg(bits_per_1k_tokens, "cost: bits_per_1k_tokens")
        if not isinstance(discover, bool):
            raise ConfigError(f"cost: discover must be true or false, got {discover!r}")
        self.discover = discover

    def resolved(self, tokens_per_query: float | None) -> QueryPolicy:
        if tokens_per_query is None or not math.isfinite(tokens_per_query):
            return EveryView()  # nothing known about the price of a query yet
        tau = self.bits_per_1k_tokens * max(float(tokens_per_query), 0.0) / 1000.0
        return Selective(tau, self.discover)

    def get_params(self) -> dict[str, Any]:
        extra = {"discover": True} if self.discover else {}
        return {"bits_per_1k_tokens": self.bits_per_1k_tokens, **extra}


def query_policy_names() -> tuple[str, ...]:
    """Every registered query policy, plugins included."""
    return QUERY_POLICIES.names()


def make_query_policy(spec: str | None) -> QueryPolicy:
    """The policy of a ``search.query_policy`` spec (None or empty: ``every``).

    Unknown names or parameters and bad values (τ < 0 or NaN, k < 1) raise `ConfigError`.
    """
    text = "every" if spec is None or not str(spec).strip() else str(spec)
    name = text.split(":", 1)[0].strip().lower()
    cls = QUERY_POLICIES[name]
    s = parse_spec(text, positional=tuple(getattr(cls, "spec_positional", ())))
    return QUERY_POLICIES.make(s.name, **s.params)  # type: ignore[no-any-return]


# -- the planner's side: spent looks --------------------------------------------------------


def _stop(marginal: FloatArray, tau: float) -> NDArray[np.int64]:
    """Index of the first marginal gain below τ along the last axis (its length if none)."""
    below = marginal < tau
    n = marginal.shape[-1]
    return np.where(below.any(axis=-1), below.argmax(axis=-1), n).astype(np.int64)


def truncate_gains(
    g: FloatArray, tau: float, by_distance: bool = False, first_free: bool = False
) -> FloatArray:
    """g after the `selective` policy: answers past the first whose marginal gain < τ unspent.

    1-D, g[..., k] for k = 0..K: g'[..., k] = g[..., min(k, k*)], k* the first k with
    g[k+1] − g[k] < τ. By distance, g[..., k_n, k_f]: far answers first, a_f = min(k_f,
    k*_far) along g[..., 0, :], then near ones along g[..., :, a_f] (module docstring).
    `first_free`: the first answer is taken whatever its gain (``discover=true``).
    """
    g = np.asarray(g, dtype=np.float64)
    k1 = g.shape[-1]
    steps = np.arange(k1)

    def marginal(a: FloatArray, free: NDArray[np.bool_] | bool) -> FloatArray:
        d = np.diff(a, axis=-1)
        if first_free:
            d[..., 0] = np.where(free, np.inf, d[..., 0])
        return d

    if not by_distance:
        stop = _stop(marginal(g, True), tau)
        return np.take_along_axis(g, np.minimum(steps, stop[..., None]), axis=-1)
    stop_f = _stop(marginal(g[..., 0, :], True), tau)  # (...,)
    a_f = np.minimum(steps, stop_f[..., None])  # (..., K+1) spent far answers per k_f
    idx_f = np.broadcast_to(a_f[..., None, :], g.shape)
    cols = np.take_along_axis(g, idx_f, axis=-1)  # cols[..., k_n, k_f] = g[..., k_n, a_f]
    near = np.swapaxes(cols, -1, -2)  # (..., k_f, k_n): near answers after a_f far ones
    stop_n = _stop(marginal(near, a_f == 0), tau)  # the first near is free after no far
    a_n = np.minimum(steps[:, None], stop_n[..., None, :])  # (..., K+1, K+1)
    return np.take_along_axis(cols, a_n, axis=-2)


def budget_losses(value: FloatArray, presence: FloatArray, k: int) -> FloatArray:
    """Expected gain the cap of `k` looks per step drops: Σ_i v_i q_i P(>= k present above i).

    value, presence: (F, ...) — the F looks a position offers, each worth v_i when its object
    is there (probability q_i); the policy takes the present looks in decreasing value.
    Returns (...). Exact for independent presences.
    """
    v = np.asarray(value, dtype=np.float64)
    q = np.asarray(presence, dtype=np.float64)
    # F looks never fill more than F slots: a cap above F drops nothing, and counting only
    # up to F keeps the table (k, ...) from growing with k (k = 10^6 was 923 MiB a step)
    k = max(1, min(int(k), v.shape[0]))
    order = np.argsort(-quantize(v), axis=0, kind="stable")  # ties by index (`numerics`)
    v = np.take_along_axis(v, order, axis=0)
    q = np.take_along_axis(q, order, axis=0)
    count = np.zeros((k, *v.shape[1:]))  # P(c looks present so far), c = 0..k−1
    count[0] = 1.0
    loss = np.zeros(v.shape[1:])
    for i in range(v.shape[0]):
        full = np.maximum(1.0 - count.sum(axis=0), 0.0)
        loss += v[i] * q[i] * full
        shifted = np.concatenate([np.zeros_like(count[:1]), count[:-1]])
        count = count * (1.0 - q[i]) + shifted * q[i]
    return loss


def first_look(g: FloatArray, by_distance: bool) -> FloatArray:
    """(..., 2) gain of one answer from the object's own cell and from farther (near, far):
    g[..., 1] twice, or (g[..., 1, 0], g[..., 0, 1]) by distance."""
    g = np.asarray(g, dtype=np.float64)
    if by_distance:
        return np.stack([g[..., 1, 0], g[..., 0, 1]], axis=-1)
    return np.stack([g[..., 1], g[..., 1]], axis=-1)


def best_per_answer(v: FloatArray, by_distance: bool) -> FloatArray:
    """(..., 2) the best mean value per answer of the next answers, starting with a near
    (own-cell) or a far look: max over k of v(k) / k, by distance max over a_f of
    v(1, a_f) / (1 + a_f) (near first) and of v(0, a_f) / a_f (far only). With k_max = 1
    this is `first_look`. A look worth little alone but much as the first of several (a far
    look at a contender under blur) is valued by the run it starts (`decisive`'s lookahead).
    """
    v = np.asarray(v, dtype=np.float64)
    if not by_distance:
        k = np.arange(1, v.shape[-1])
        per = v[..., 1:] / k
        return np.stack([per.max(axis=-1), per.max(axis=-1)], axis=-1)
    k_f = np.arange(v.shape[-1])
    near = (v[..., 1, :] / (1 + k_f)).max(axis=-1)
    far = (v[..., 0, 1:] / k_f[1:]).max(axis=-1)
    return np.stack([near, far], axis=-1)


def budget_window_losses(
    k: int,
    known_first: FloatArray,
    new_first: FloatArray,
    state: SemanticState,
    disc: FloatArray,
    origin: Cell,
    image_radius: int,
    p_detect: float,
    requery_same_cell: bool,
    in_view: NDArray[np.bool_] | None = None,
) -> FloatArray:
    """(L*L,) expected gain a cap of `k` looks per step drops at each window position.

    known_first (N_t, 2) and new_first (2,): first-look gains (near, far) of the known
    candidates and of a discovery (`first_look`); disc (L, L): the discovery probability p_c
    of each window cell (0 at known candidates and off the grid); origin: the grid cell of
    window cell (0, 0). A look at a known candidate is there with probability p_d unless the
    position is a viewpoint already used for it (without re-query), a discovery's with
    p_c · p_d (module docstring, ``budget``). On a known map, `in_view` (F_img, L, L) says
    which camera offsets each position sees (line of sight); a look it does not see is none.
    """
    side = disc.shape[0]
    ri = int(image_radius)
    offs = footprint_offsets(ri)
    full = side + 2 * ri  # padded: a known candidate just outside the window is still seen
    base = np.zeros((full, full))
    base[ri : ri + side, ri : ri + side] = disc
    value = np.zeros((2, full, full))
    value[:, ri : ri + side, ri : ri + side] = np.asarray(new_first)[:, None, None]
    blocked = np.zeros((len(offs), side, side), dtype=bool)
    ox, oy = origin
    for j, (cx, cy) in enumerate(state.cells):
        wx, wy = cx - ox + ri, cy - oy + ri
        if not (0 <= wx < full and 0 <= wy < full):
            continue
        base[wx, wy] = 1.0
        value[:, wx, wy] = known_first[j]
        if requery_same_cell:
            continue
        for qx, qy in state.queried_from[j]:
            dx, dy = cx - qx, cy - qy
            px, py = qx - ox, qy - oy
            if max(abs(dx), abs(dy)) <= ri and 0 <= px < side and 0 <= py < side:
                blocked[(dx + ri) * (2 * ri + 1) + (dy + ri), px, py] = True
    if in_view is not None:
        blocked |= ~in_view
    vals = np.empty((len(offs), side, side))
    pres = np.empty((len(offs), side, side))
    for f, (dx, dy) in enumerate(offs):
        sl = (slice(ri + dx, ri + dx + side), slice(ri + dy, ri + dy + side))
        vals[f] = value[0 if dx == 0 and dy == 0 else 1][sl]
        pres[f] = np.where(blocked[f], 0.0, base[sl] * p_detect)
    return budget_losses(vals, pres, k).ravel()


# -- the agent's side: the gain of one more look --------------------------------------------


def look_gain_model(
    model: SemanticObservationModel,
    attributes: Sequence[str],
    targets: Sequence[Target],
    blur: BlurConfig,
    image_radius: int,
    rng: np.random.Generator,
    n_samples: int = LOOK_SAMPLES,
    k_max: int = 1,
) -> SemanticGainModel:
    """A next-look `SemanticGainModel` (k_max = 1 unless a policy looks further ahead;
    (near, far) classes under distance blur, at most one near answer)."""
    dist = DistanceBlur.from_config(blur, int(image_radius))
    return SemanticGainModel.create(
        model,
        attributes,
        targets,
        k_max=int(k_max),
        rng=rng,
        n_samples=n_samples,
        distance=dist,
        near_max=None if dist is None else 1,
    )


def next_look_decision_values(
    gain: SemanticGainModel, state: SemanticState, looks: Sequence[tuple[Cell, int]]
) -> FloatArray:
    """Expected rise of max π (eq. 18–19) per answer of the run of answers a look starts
    (object cell, viewing distance): `SemanticGainModel.decision_by_answers` read by
    `best_per_answer` (near / far class under distance blur); with a one-look model
    (k_max = 1) the rise after this one answer."""
    if not looks:
        return np.zeros(0)
    v_known, v_new = gain.decision_by_answers(state)
    split = gain.distance is not None
    return _per_look(best_per_answer(v_known, split), best_per_answer(v_new, split), state, looks)


def next_look_gains(
    gain: SemanticGainModel, state: SemanticState, looks: Sequence[tuple[Cell, int]]
) -> FloatArray:
    """Expected eq. 12 drop (bits) of one more answer per look (object cell, viewing distance).

    g_j(1) for a known candidate, g_new(1) for an undiscovered object; with a distance model
    g(1, 0) from the object's own cell and g(0, 1) from farther (module docstring).
    """
    if not looks:
        return np.zeros(0)
    g_known, g_new = gain.gains_by_answers(state)
    split = gain.distance is not None
    return _per_look(first_look(g_known, split), first_look(g_new, split), state, looks)


def _per_look(
    known: FloatArray,
    new: FloatArray,
    state: SemanticState,
    looks: Sequence[tuple[Cell, int]],
) -> FloatArray:
    """Each look's value: its object's (near, far) pair — `known` (N_t, 2) for a discovered
    candidate, `new` (2,) otherwise — at its class (own cell: near; farther: far)."""
    row = {c: j for j, c in enumerate(state.cells)}
    out = np.empty(len(looks))
    for i, (cell, distance) in enumerate(looks):
        j = row.get((int(cell[0]), int(cell[1])))
        out[i] = (new if j is None else known[j])[0 if int(distance) == 0 else 1]
    return out
