"""``eig-global``: the EIG planner plus macro-actions past its horizon (issue 28, DESIGN §9).

Every step it scores (a) the local H-step paths exactly as ``eig`` does
(`EIGPlanner.score_paths`; rate = best score / H) and (b) up to ``goals`` macro-actions —
a shortest path on the known map's free-cell graph (`navigation.shortest_path_tree`, scipy
``csgraph``) to a goal more than H moves away: a known candidate's sharp look, the entry of
a cluster of uncertain cells (a frontier) or its centre (a region), `planning.macro` —
each valued by the same α·I_sp + β·I_sem over the whole path (exact spatial EIG with line
of sight, the semantic decomposition of `planning.semantic_gain`), per move of travel. A
macro-action whose rate beats (1 + ``margin``) × the local rate (quantized; ties: local,
then the first goal in `macro.pick_goals` order) gives the move: the first cell of its
path. It replans every step; the goal being followed stays valued (even within H) and
needs only to match the local rate, so the robot does not dither at the switch.

When no macro-action is worth the trip (or none exists: nothing uncertain past the
horizon, the robot's free region smaller than H + 1 moves) the move is ``eig``'s, bit for
bit, and ``info["global_goals"]`` says how many goals were valued (0: none reachable —
documented fallback, no error: late in an episode every goal may be resolved). On a map
with walls only feasible moves are taken (the tree's paths follow `FloorPlan.move_table`).

What the valuation leaves out: a per-step query cap's dropped looks (`query_policy`
``budget``) are not charged along a macro path (its rate is an upper bound there), and
counts past the tables' k_max = H are clipped (a lower bound). In a team (``team.robots``
> 1) each robot plans with it alone (no claims: `coordinated.team_planner` keeps only
``eig`` claim-aware); collisions are resolved by the team loop's waits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.numerics import argmax_first, quantize
from vlmsearch.planning.base import AgentView, PlanResult, register_planner
from vlmsearch.planning.eig import EIGPlanner, weighting_key, weighting_label
from vlmsearch.planning.macro import (
    GOAL_KINDS,
    MacroGoal,
    StackedViews,
    candidate_goals,
    cluster_goals,
    look_value_map,
    path_gains,
    pick_goals,
    stack_views,
    uncertain_cells,
    viewpoints,
)
from vlmsearch.planning.navigation import shortest_path_tree
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import visibility

#: `GlobalEIGPlanner` is published by `vlmsearch.planning` (its one home).
__all__: list[str] = []

#: Most goals valued per step (`goals`).
MAX_GOALS = 64


@register_planner("eig-global")
class GlobalEIGPlanner(EIGPlanner):
    """Receding-horizon EIG (eq. 15) with macro-actions to goals past the horizon.

    Parameters
    ----------
    alpha, beta:
        Weights of spatial and semantic EIG, as ``eig``'s (both >= 0, not both 0).
    goals:
        Goals valued exactly per step, K in [1, 64] (candidates' sharp looks, frontier
        and region goals; `macro.pick_goals`).
    margin:
        A macro-action replaces the local move only when its rate exceeds (1 + margin) ×
        the local rate; the goal being followed needs only to match the local rate
        (hysteresis: no dithering at the switch). Finite, >= 0.
    horizon:
        The local search's H; None (always, in a run) reads ``search.horizon``.
    semantic_samples:
        Monte Carlo samples of future VLM answers per candidate, as ``eig``'s.
    """

    name = "eig-global"
    display_name = "EIG-Global"
    spec_positional = ("alpha", "beta")

    @staticmethod
    def condition_key(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """Study key ``eig-global-ALPHA-BETA`` (then ``-k=v`` for any other parameter set)."""
        return weighting_key("eig-global", params, full)

    @staticmethod
    def condition_label(params: Mapping[str, Any], full: Mapping[str, Any]) -> str:
        """``EIG-Global (.5,.5)`` (then ``, k=v`` for any other parameter set)."""
        return weighting_label("EIG-Global", params, full)

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters and values (scikit-learn style)."""
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "goals": self.goals,
            "margin": self.margin,
            "horizon": self.horizon,
            "semantic_samples": self.semantic_samples,
        }

    def __init__(
        self,
        alpha: float = 0.5,
        beta: float = 0.5,
        goals: int = 8,
        margin: float = 0.25,
        horizon: int | None = None,
        semantic_samples: int = 2048,
    ) -> None:
        if isinstance(goals, bool) or not isinstance(goals, int) or not 1 <= goals <= MAX_GOALS:
            raise ConfigError(f"goals must be an integer in [1, {MAX_GOALS}], got {goals!r}")
        bad = isinstance(margin, bool) or not isinstance(margin, int | float)
        if bad or not math.isfinite(margin) or margin < 0:
            raise ConfigError(f"margin must be a finite number >= 0, got {margin!r}")
        super().__init__(alpha, beta, horizon, "exact", 64, semantic_samples)
        self.goals = int(goals)
        self.margin = float(margin)

    def check_world(self, plan: FloorPlan, start: Cell, horizon: int) -> None:
        """Refuse a map where no goal can ever be reachable past the horizon (one line).

        Macro-actions go to goals more than H moves away; when no free cell of the start's
        region is that far, every plan is `eig`'s local one. Late in an episode "no goal" is
        normal (all resolved: `info["global_goals"] = 0`), but a map that never has one is
        a configuration mistake. Called when a run starts (`episode`), before any step.
        """
        h = int(self.horizon if self.horizon is not None else horizon)
        if not plan.is_free(start):
            return  # the layout refuses a start in a wall first
        hops = shortest_path_tree(plan, start).hops
        far = float(hops[np.isfinite(hops)].max())
        if far <= h:
            raise ConfigError(
                f"eig-global: no goal is reachable on this map: every free cell of the "
                f"start's region is within H = {h} moves of {tuple(start)} (the farthest is "
                f"{far:.0f}), so no macro-action can be taken; use eig (its local search)"
            )

    def reset(self) -> None:
        super().reset()
        self._views: dict[tuple[object, ...], tuple[Any, Any]] = {}
        self._goal: Cell | None = None  # the goal being followed (hysteresis)
        self._stack: tuple[Any, ...] | None = None  # `_stacked_views`' last

    # -- macro-actions --------------------------------------------------------------------

    def _look_map(self, view: AgentView, h: int) -> np.ndarray | None:
        """Δ_sp of a first look at every cell: row 0 of the cached eq. 13 table (`eig`)."""
        if self.alpha <= 0 or self._sp_table is None or self._sp_key is None:
            return None
        pad = int(self._sp_key[2])  # type: ignore[call-overload]
        w, hh = view.shape
        return self._sp_table[0, pad : pad + w, pad : pad + hh]

    def _viewpoints(self, vis: Any, cell: Cell, ri: int, used: frozenset[Cell]) -> Any:
        key = (id(vis), cell, ri, used)
        hit = self._views.get(key)
        if hit is None:
            if len(self._views) > 4096:
                self._views.clear()
            hit = viewpoints(vis, cell, ri, used)
            self._views[key] = hit
        return hit

    def _stacked_views(
        self,
        vis: Any,
        ri: int,
        known: tuple[Cell, ...],
        used: tuple[frozenset[Cell], ...],
        requery: bool,
    ) -> StackedViews:
        """The known candidates' unused viewpoints, stacked (`macro.stack_views`); rebuilt
        only when the candidates or a used set change (a new answer), else the last one."""
        last = self._stack
        if (
            last is not None
            and last[0] is vis
            and last[1] == (ri, requery)
            and last[2] == known
            and len(last[3]) == len(used)
            and all(a is b for a, b in zip(last[3], used, strict=True))
        ):
            return last[4]
        views = [
            self._viewpoints(vis, c, ri, frozenset() if requery else u)
            for c, u in zip(known, used, strict=True)
        ]
        stacked = stack_views(views)
        self._stack = (vis, (ri, requery), known, used, stacked)
        return stacked

    def _macro(
        self, view: AgentView, h: int
    ) -> tuple[list[MacroGoal], list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
        """(goals, their paths, I_sp, I_sem, α·I_sp + β·I_sem) of the macro-actions."""
        plan = view.known_map
        if plan.shape != tuple(view.shape):
            raise ConfigError(f"floor plan {plan.shape} does not match the grid {view.shape}")
        empty = np.zeros(0)
        if not plan.is_free(view.position):
            return [], [], empty, empty, empty
        tree = shortest_path_tree(plan, view.position)
        r, ri = int(view.sensor.radius), int(view.sensor.imaging_radius)
        vis = visibility(plan, r)
        p = np.asarray(view.spatial.p, dtype=np.float64)
        p_d, p_fa = view.sensor.p_detect, view.sensor.p_false_alarm
        requery = bool(view.requery_same_cell)
        near_max = h if requery else 1
        known: tuple[Cell, ...] = ()
        used: tuple[frozenset[Cell], ...] = ()
        g_known = np.zeros((0, h + 1))
        g_new = np.zeros(h + 1)
        new_rows = None
        if self.beta > 0 and self._sem_last is not None:  # the tables `score_paths` built
            state, g_known, g_new, thinned = self._sem_last
            known, used = state.cells, state.queried_from
            if thinned is not None and state.undiscovered is not None:
                new_rows = (thinned, tuple(state.undiscovered.p_grid))
        split = g_new.ndim == 2
        first_new = float(g_new[0, 1] if split else g_new[1]) if g_new.shape[0] > 1 else 0.0
        if split:
            look = self.beta * np.stack([g_known[:, 1, 0], g_known[:, 0, 1]], axis=1)
        else:
            look = self.beta * np.repeat(g_known[:, 1:2], 2, axis=1)
        open_cells = plan.free.copy()
        for c in known:
            open_cells[c] = False
        d_sp = self._look_map(view, h)
        value = look_value_map(d_sp, p, first_new, self.alpha, self.beta, open_cells)
        limit = (self.goals, h, self._goal)
        clusters = cluster_goals(value, uncertain_cells(value, open_cells), tree, limit)
        views = self._stacked_views(vis, ri, known, used, requery)
        cands = candidate_goals(known, views, look, tree)
        goals = pick_goals(cands, clusters, tree, self.goals, h, self._goal)
        if not goals:
            return [], [], empty, empty, empty
        paths = [tree.path_to(g.cell) for g in goals]
        i_sp, i_sem = path_gains(
            paths,
            p,
            vis,
            ri,
            p_d,
            p_fa,
            known,
            views,
            g_known,
            g_new,
            near_max,
            new_rows,
            spatial=self.alpha > 0,
        )
        return goals, paths, i_sp, i_sem, self.alpha * i_sp + self.beta * i_sem

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        self._sem_last = None
        scores = self.score_paths(view, rng)
        if not scores.feasible.any():
            return PlanResult((0, 0), info={"plan_ms": (time.perf_counter() - t0) * 1e3})
        best = scores.best()
        h = scores.horizon
        rate_local = float(scores.score[best]) / h
        goals, paths, i_sp, i_sem, value = self._macro(view, h)
        info: dict[str, float] = {"global_goals": float(len(goals)), "rate_local": rate_local}
        if goals:
            lens = np.array([len(q) for q in paths], dtype=np.float64)
            rate = value / lens
            need = np.array(
                [
                    rate_local
                    if g.cell == self._goal
                    else rate_local + self.margin * abs(rate_local)
                    for g in goals
                ]
            )
            ok = quantize(rate) > quantize(need)
            ok |= np.array([g.cell == self._goal for g in goals]) & (
                quantize(rate) >= quantize(need)
            )
            k = argmax_first(rate)
            info["rate_global"] = float(rate[k])
            if ok.any():
                k = argmax_first(rate, ok)
                path = paths[k]
                x0, y0 = view.position
                move = (int(path[0, 0]) - int(x0), int(path[0, 1]) - int(y0))
                g = goals[k]
                info.update(
                    {
                        "I_sp": float(i_sp[k]),
                        "I_sem": float(i_sem[k]),
                        "score": float(value[k]),
                        "mode": 1.0,
                        "goal_x": float(g.cell[0]),
                        "goal_y": float(g.cell[1]),
                        "goal_kind": float(GOAL_KINDS.index(g.kind)),
                        "goal_moves": float(len(path)),
                        "plan_ms": (time.perf_counter() - t0) * 1e3,
                    }
                )
                shown = tuple((int(a), int(b)) for a, b in path[:h])
                self._goal = g.cell if len(path) > 1 else None
                return PlanResult(move, shown, info)
        self._goal = None
        res = scores.plan_result(view.position, best, t0)
        info.update(res.info)
        info["mode"] = 0.0
        info["plan_ms"] = (time.perf_counter() - t0) * 1e3
        return PlanResult(res.move, res.path, info)
