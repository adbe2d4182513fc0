"""The search task as a pomdp-py POMDP, for the `pouct` planner (optional extra ``pomdp``).

Imported only by `planning.pouct` when it plans (it needs ``pomdp_py`` at import time).

**State.** A sampled truth — the N object cells, which one is the target and the true value
of every described attribute of each object — together with the robot cell and the agent's
belief along the simulated history: the occupancy map (an overlay of the cells changed since
the root on the real map), the log-evidence Λ of every object it has answers about, and the
odds sums (Z, Y) of eq. 10–12, so the eq. 12 entropy after each step costs O(1). Carrying
the belief in the state makes an information reward a state reward (a belief-MDP state);
the POUCT tree itself branches on actions and observations only.

**Root sampling** (`BeliefSampler`, from our beliefs, one truth per simulation): the target
is a discovered candidate j with probability π_j, else (π∅) an undiscovered object; the
N − N_t undiscovered objects lie on distinct non-candidate cells drawn in proportion to the
occupancy belief p (eq. 3–5); a non-target candidate's values are drawn from its fused
distributions (eq. 8) conditioned on not matching the whole description, an undiscovered
non-target's uniformly (same condition); the target has the described values.

**Actions**: the 8 moves of eq. 2 that stay on the grid (the declaration is the shared
stopping rule: the planner never declares); on a floor plan, the moves
`FloorPlan.feasible_moves` allows (no wall, no corner cutting), in the tree and in rollouts.
**Transition + observation** (one `pomdp_py.BlackboxModel` draw): the robot moves; every
cell of the occupancy footprint fires with p_d if it holds an object, p_fa if not (eq. 3–5
update of the overlay); every object detected within the camera's range, from a robot cell
it was not imaged from (unless ``requery_same_cell``), gets one VLM answer from the semantic
observation model of the calibration — one quality quantile per view, shifted by distance
blur exactly as the EIG planner models it (`planning.distance_blur`), its bin, the bin's
weight w, and per described attribute an answer q drawn from the bin's answers for the true
value — fused by eq. 7. The observation that keys the tree is coarse: the footprint's
detection bits, and per answer the object cell and which described attributes it reads as
the target's value.

**On a floor plan** (`AgentView.floor_plan` with walls; the open grid is unchanged, bit for
bit, the same random draws included): the footprint is the cells *in view* of the
visibility table (line of sight; a cell behind a wall neither fires nor is imaged — its
uniform draw is still taken, so the stream does not depend on the map), and the sampled
undiscovered objects lie on free cells only.

The query policy modelled is the paper's ``every`` (a view is always asked about).

**Reward**: α·(drop of the spatial entropy H^sp) + β·(drop of the eq. 12 entropy H^sem)
realized by the step, in bits. Its expectation over the model is the α·I_sp + β·I_sem of
eq. 15 for that step, so a depth-H search optimizes the EIG objective closed-loop (the
planner reacts to each simulated observation) where `eig` scores open-loop paths.

Randomness: one `np.random.Generator` per plan draws every truth, detection, answer and
rollout move; UCB1 and the final argmax break ties by the fixed move order. With a fixed
number of simulations a plan is a pure function of (view, generator state).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pomdp_py

from vlmsearch.belief.identity import EPS_MU
from vlmsearch.belief.semantic import EPS_Q
from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView
from vlmsearch.planning.distance_blur import DistanceBlur
from vlmsearch.planning.navigation import sensor_visibility, walled_plan
from vlmsearch.planning.paths import MOVE_OFFSETS
from vlmsearch.world.grid import Cell

__all__ = ["MoveAction", "SearchDomain", "plan_pouct"]

_LN2 = math.log(2.0)


def _h(p: float) -> float:
    """Binary entropy in bits (scalar, §III-A)."""
    if p <= 0.0 or p >= 1.0:
        return 0.0
    return -(p * math.log(p) + (1.0 - p) * math.log(1.0 - p)) / _LN2


def _olo(o: float) -> float:
    return o * math.log(o)


class MoveAction(pomdp_py.Action):
    """One 8-connected move (dx, dy)."""

    def __init__(self, dx: int, dy: int) -> None:
        self.delta = (int(dx), int(dy))

    def __hash__(self) -> int:
        return hash(self.delta)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MoveAction) and other.delta == self.delta

    def __repr__(self) -> str:
        return f"Move{self.delta}"


ALL_MOVES: tuple[MoveAction, ...] = tuple(MoveAction(int(a), int(b)) for a, b in MOVE_OFFSETS)


class Obs(pomdp_py.Observation):
    """The coarse observation keying the tree (see the module docstring)."""

    def __init__(self, key: tuple[Any, ...]) -> None:
        self.key = key

    def __hash__(self) -> int:
        return hash(self.key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Obs) and other.key == self.key


class Truth:
    """One sampled truth: object cells (flat index → object), target, true values."""

    __slots__ = ("objects", "target", "values")

    def __init__(self, objects: dict[int, int], target: int, values: list[tuple[int, ...]]):
        self.objects = objects
        self.target = target
        self.values = values


class SearchState(pomdp_py.State):
    """Truth + robot cell + the belief along the simulated history (compared by identity)."""

    def __init__(
        self,
        truth: Truth,
        pos: Cell,
        sp: dict[int, float],
        lam: dict[int, tuple[np.ndarray, ...]],
        odds: dict[int, float],
        zy: tuple[float, float, float],
        used: frozenset[tuple[int, Cell]],
        obs: Obs | None = None,
        reward: float = 0.0,
    ) -> None:
        self.truth, self.pos, self.sp, self.lam, self.odds = truth, pos, sp, lam, odds
        self.zy, self.used, self.obs, self.reward = zy, used, obs, reward

    def __hash__(self) -> int:
        return id(self)

    def __eq__(self, other: object) -> bool:
        return self is other


class SearchDomain:
    """Everything fixed during one plan: the root beliefs, the models, the generator."""

    def __init__(
        self, view: AgentView, rng: np.random.Generator, alpha: float, beta: float
    ) -> None:
        self.rng = rng
        self.root_pos: Cell = (int(view.position[0]), int(view.position[1]))
        self.alpha, self.beta = float(alpha), float(beta)
        self.shape = view.shape
        w, h = view.shape
        sp = view.spatial
        self.p_d, self.p_fa = float(sp.p_detect), float(sp.p_false_alarm)
        self.p0: list[float] = np.asarray(sp.probabilities, dtype=np.float64).ravel().tolist()
        self.h0: list[float] = [_h(p) for p in self.p0]
        r = view.sensor.radius
        self.offsets = [(dx, dy) for dx in range(-r, r + 1) for dy in range(-r, r + 1)]
        self.r_img = view.sensor.imaging_radius
        self.requery = bool(view.requery_same_cell)
        sem = view.semantic
        self.n_total = sem.n_total
        self.ids: list[Cell] = [(int(c[0]), int(c[1])) for c in sem.candidate_ids]
        self.n_known = len(self.ids)
        if any(not isinstance(t, (int, np.integer)) for t in sem.described_targets):
            # A weighted description (several acceptable values) would need the target's
            # true values drawn from D_a and eq. 9's Σ_v D_a(v) p(v) in every simulation.
            raise ConfigError(
                "pouct plans for crisp descriptions only (one value per described attribute); "
                "use eig, frontier or greedy for a weighted description"
            )
        self.targets: list[int] = [int(t) for t in sem.described_targets]  # type: ignore[arg-type]
        lam = sem.described_log_evidence()
        self.root_lam = {j: tuple(np.array(a[j]) for a in lam) for j in range(self.n_known)}
        mu = np.clip(sem.compatibilities(), EPS_MU, 1.0 - EPS_MU)
        odds = mu / (1.0 - mu)
        self.root_odds = {j: float(o) for j, o in enumerate(odds)}
        z = float(odds.sum()) + (self.n_total - self.n_known)
        y = float((odds * np.log(odds)).sum())
        self.root_zy = (z, y, (math.log(z) - y / z) / _LN2)
        _, pi, pi0 = sem.posterior()
        target_p = np.append(np.asarray(pi, dtype=np.float64), max(float(pi0), 0.0))
        self.target_cum = np.cumsum(target_p / target_p.sum())
        self.k = [int(a.shape[1]) for a in lam] if lam else []
        self.target_row = np.asarray(self.targets, dtype=np.int64)
        # cumulative fused distributions (eq. 8), (N_t, A, K_max), padded past K_a with 2.0
        k_max = max(self.k, default=1)
        self.cum_fused = np.full((self.n_known, len(self.k), k_max), 2.0)
        for a, arr in enumerate(lam):
            e = np.exp(arr - arr.max(axis=1, keepdims=True))
            self.cum_fused[:, a, : self.k[a]] = np.cumsum(e / e.sum(axis=1, keepdims=True), axis=1)
        self.k_arr = np.asarray(self.k, dtype=np.int64)
        model = view.observation_model
        names = sem.described_attributes
        self.att = [model[n] for n in names]
        self.log_answers = [np.log(np.maximum(a.answers, EPS_Q)) for a in self.att]
        self.answers = [np.asarray(a.answers) for a in self.att]
        self.cum_bins = [np.cumsum(a.bin_probs) for a in self.att]
        self.weights = [np.asarray(a.weights, dtype=np.float64) for a in self.att]
        self.blur = DistanceBlur.from_config(view.blur, self.r_img)
        used = {
            (self.ids.index(c), v)
            for c, vs in view.queried_from.items()
            if c in self.ids
            for v in vs
        }
        self.root_used = frozenset(used)
        self.candidate_flat = {c[0] * h + c[1] for c in self.ids}
        plan = walled_plan(view)
        # on a map, objects lie on free cells only (walls are certainly empty)
        free = np.ones(w * h, dtype=bool) if plan is None else plan.free.ravel().copy()
        free[list(self.candidate_flat)] = False
        self.free_cells = np.flatnonzero(free)
        # undiscovered objects lie on distinct cells drawn ∝ p without replacement (Gumbel
        # top-k; a floor keeps every cell possible, so enough cells are left)
        self.free_logp = np.log(np.asarray(self.p0)[self.free_cells] + 1e-12)
        self._moves: dict[Cell, tuple[MoveAction, ...]] = {}
        # on a map: the motion rule and, per robot cell, which footprint offsets are in view
        # (THE visibility table, `world.visibility`; offsets in `footprint_offsets` order)
        self.plan = plan
        self.in_view = None if plan is None else sensor_visibility(view, plan).mask

    # -- actions ---------------------------------------------------------------------------

    def moves(self, pos: Cell) -> tuple[MoveAction, ...]:
        """The feasible moves from `pos`, in `MOVE_OFFSETS` order (cached)."""
        got = self._moves.get(pos)
        if got is None:
            w, h = self.shape
            if self.plan is not None:
                ok = self.plan.move_table[pos[0], pos[1]]
                got = tuple(m for m, f in zip(ALL_MOVES, ok, strict=True) if f)
            else:
                got = tuple(
                    m
                    for m in ALL_MOVES
                    if 0 <= pos[0] + m.delta[0] < w and 0 <= pos[1] + m.delta[1] < h
                )
            self._moves[pos] = got
        return got

    # -- root sampling ---------------------------------------------------------------------

    def _values(self, target: int, n_new: int) -> list[tuple[int, ...]]:
        """True described values of the N_t known and `n_new` new objects (module doc)."""
        rng = self.rng
        n_attr = len(self.k)
        n = self.n_known + n_new
        vals = np.empty((n, n_attr), dtype=np.int64)
        redo = np.ones(n, dtype=bool)
        redo[target] = False
        vals[target] = self.target_row
        for _ in range(20):  # non-targets: redraw any that match the whole description
            rows = np.flatnonzero(redo)
            if rows.size == 0:
                break
            u = rng.random((rows.size, n_attr))
            known = rows < self.n_known
            if known.any():
                cum = self.cum_fused[rows[known]]
                vals[rows[known]] = (u[known][:, :, None] >= cum).sum(axis=2)
            vals[rows[~known]] = np.floor(u[~known] * self.k_arr).astype(np.int64)
            np.minimum(vals, self.k_arr - 1, out=vals)
            redo[rows] = (vals[rows] == self.target_row).all(axis=1)
        for r in np.flatnonzero(redo):  # still matching after 20 draws: change one value
            vals[r, 0] = (self.targets[0] + 1 + int(rng.integers(self.k[0] - 1))) % self.k[0]
        return [tuple(row) for row in vals.tolist()]

    def sample_root(self) -> SearchState:
        """One root state drawn from our beliefs (see the module docstring)."""
        rng = self.rng
        t = min(int(np.searchsorted(self.target_cum, rng.random(), side="right")), self.n_known)
        h = self.shape[1]
        objects = {c[0] * h + c[1]: j for j, c in enumerate(self.ids)}
        n_new = min(self.n_total - self.n_known, self.free_cells.size)
        target = t
        if n_new > 0:
            keys = self.free_logp + rng.gumbel(size=self.free_logp.size)
            top = np.argpartition(-keys, n_new - 1)[:n_new]
            cells = self.free_cells[np.sort(top)]
            if t == self.n_known:  # the target is not discovered yet: one of the new objects
                target = self.n_known + int(rng.integers(n_new))
            for i, flat in enumerate(cells.tolist()):
                objects[int(flat)] = self.n_known + i
        elif t == self.n_known:  # no room for an undiscovered target (π∅ = 0 up to rounding)
            target = self.n_known - 1
        truth = Truth(objects, target, self._values(target, n_new))
        # the root belief is shared: `step` copies what it changes
        return SearchState(
            truth, self.root_pos, {}, self.root_lam, self.root_odds, self.root_zy, self.root_used
        )

    # -- one step of the generative model --------------------------------------------------

    def step(self, s: SearchState, action: MoveAction) -> SearchState:
        """(s', o, r) ~ G(s, a): move, sense, answer, fuse; o and r are stored in s'."""
        rng = self.rng
        w, h = self.shape
        x, y = s.pos[0] + action.delta[0], s.pos[1] + action.delta[1]
        truth = s.truth
        sp = dict(s.sp)
        p0, h0 = self.p0, self.h0
        p_d, p_fa = self.p_d, self.p_fa
        u = rng.random(len(self.offsets))
        bits = 0
        r_sp = 0.0
        views: list[tuple[int, int, int]] = []
        seen = None if self.in_view is None else self.in_view[x, y]
        for b, (dx, dy) in enumerate(self.offsets):
            cx, cy = x + dx, y + dy
            if not (0 <= cx < w and 0 <= cy < h):
                continue
            if seen is not None and not seen[b]:
                continue  # behind a wall (or a wall): not sensed, never imaged
            i = cx * h + cy
            obj = truth.objects.get(i)
            fired = bool(u[b] < (p_d if obj is not None else p_fa))
            p = sp.get(i)
            if p is None:
                p, h_old = p0[i], h0[i]
            else:
                h_old = _h(p)
            if fired:
                bits |= 1 << b
                num, den = p * p_d, p * p_d + (1.0 - p) * p_fa
            else:
                num, den = p * (1.0 - p_d), p * (1.0 - p_d) + (1.0 - p) * (1.0 - p_fa)
            q = num / den if den > 0.0 else p
            r_sp += h_old - _h(q)
            sp[i] = q
            if fired and obj is not None and max(abs(dx), abs(dy)) <= self.r_img:
                views.append((obj, i, max(abs(dx), abs(dy))))
        used = s.used
        lam, odds = s.lam, s.odds
        z, yy, ent = s.zy
        answers: list[tuple[int, int]] = []
        pos = (x, y)
        for obj, flat, dist in views:
            if not self.requery and (obj, pos) in used:
                continue
            used = used | {(obj, pos)}
            if lam is s.lam:
                lam, odds = dict(s.lam), dict(s.odds)
            new_lam, read = self._answer(truth.values[obj], lam.get(obj), dist)
            lam[obj] = new_lam
            mu = 1.0
            for a, t in zip(new_lam, self.targets, strict=True):
                e = np.exp(a - a.max())
                mu *= float(e[t] / e.sum())
            mu = min(max(mu, EPS_MU), 1.0 - EPS_MU)
            o_new = mu / (1.0 - mu)
            o_old = odds.get(obj, 1.0)
            odds[obj] = o_new
            z = z - o_old + o_new
            yy = yy - _olo(o_old) + _olo(o_new)
            answers.append((flat, read))
        new_ent = (math.log(z) - yy / z) / _LN2 if answers else ent
        reward = self.alpha * r_sp + self.beta * (ent - new_ent)
        obs = Obs((bits, tuple(answers)))
        return SearchState(truth, pos, sp, lam, odds, (z, yy, new_ent), used, obs, reward)

    def _answer(
        self, true_values: tuple[int, ...], lam: tuple[np.ndarray, ...] | None, dist: int
    ) -> tuple[tuple[np.ndarray, ...], int]:
        """One simulated VLM answer fused into Λ (eq. 7); also which attributes read as the
        target's value (a bit per described attribute)."""
        rng = self.rng
        qu = float(rng.random())
        if self.blur is not None and dist > 0:
            qu = float(self.blur.quantile(qu, dist))
        out = []
        read = 0
        for a, v in enumerate(true_values):
            cum = self.cum_bins[a]
            b = min(int(np.searchsorted(cum, qu, side="right")), cum.size - 1)
            table = self.log_answers[a]
            s_idx = int(rng.integers(table.shape[2]))
            base = lam[a] if lam is not None else np.zeros(self.k[a])
            out.append(base + self.weights[a][b] * table[b, v, s_idx])
            if int(np.argmax(self.answers[a][b, v, s_idx])) == self.targets[a]:
                read |= 1 << a
        return tuple(out), read


class _Belief(pomdp_py.GenerativeDistribution):
    def __init__(self, domain: SearchDomain) -> None:
        self.domain = domain

    def random(self, **kwargs: Any) -> SearchState:
        return self.domain.sample_root()


class _Model(pomdp_py.BlackboxModel):
    def __init__(self, domain: SearchDomain) -> None:
        self.domain = domain

    def sample(
        self, state: SearchState, action: MoveAction, **kwargs: Any
    ) -> tuple[Any, Any, float, int]:
        nxt = self.domain.step(state, action)
        return nxt, nxt.obs, nxt.reward, 1  # pomdp-py 1.3.5 wants (s', o, r, n_steps)


class _Policy(pomdp_py.RolloutPolicy):
    """Feasible moves; rollouts pick one uniformly with the plan's generator."""

    def __init__(self, domain: SearchDomain) -> None:
        self.domain = domain

    def get_all_actions(self, state: Any = None, history: Any = None) -> tuple[MoveAction, ...]:
        pos = self.domain.root_pos if state is None else state.pos
        return self.domain.moves(pos)

    def rollout(self, state: Any, history: Any = None) -> MoveAction:
        moves = self.domain.moves(state.pos)
        return moves[int(self.domain.rng.integers(len(moves)))]


def plan_pouct(
    view: AgentView,
    rng: np.random.Generator,
    *,
    budget_ms: float,
    num_sims: int | None,
    max_depth: int,
    exploration_const: float,
    discount: float,
    alpha: float,
    beta: float,
) -> tuple[Cell, dict[str, float]]:
    """One POUCT search from the view's beliefs: the move and diagnostics (sims, value)."""
    domain = SearchDomain(view, rng, alpha, beta)
    policy = _Policy(domain)
    agent = pomdp_py.Agent(_Belief(domain), policy, blackbox_model=_Model(domain))
    planner = pomdp_py.POUCT(
        max_depth=int(max_depth),
        planning_time=-1.0 if num_sims is not None else float(budget_ms) / 1e3,
        num_sims=int(num_sims) if num_sims is not None else -1,
        discount_factor=float(discount),
        exploration_const=float(exploration_const),
        num_visits_init=0,
        value_init=0,
        rollout_policy=policy,
        show_progress=False,
    )
    action = planner.plan(agent)
    root = agent.tree
    value = float(root[action].value) if root is not None and root[action] is not None else 0.0
    info = {"sims": float(planner.last_num_sims), "value": value}
    return action.delta, info
