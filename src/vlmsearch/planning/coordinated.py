"""Coordinated team planning: sequential greedy EIG over the paths the others already chose.

Robots plan in turn (robot 0 first). Robot i scores its 8^H paths (eq. 15) given the
`Claims` of the paths robots 0..i-1 chose this step, so what those paths will gather is not
valued twice:

* **spatial term, exact through look counts**: a cell the earlier paths look at n times
  is worth Δ[n + k] for this robot's (k+1)-th look at it (eq. 13's marginal table from look
  n on), instead of Δ[k];
* **semantic term, through query opportunities** (as the single-robot planner counts
  them): a robot cell on an earlier path within the camera's range of a known candidate
  is a claimed viewpoint of it (added to its queried-from set, so it is no opportunity of
  this robot); a possible discovery at a cell the earlier paths image n times keeps the
  probability that they miss it, p · (1 − p_d)^n.

The first move of robot i avoids the next cells of robots 0..i-1 and the current cells
of robots i+1..K-1, so the team never plans two robots into one cell (a robot hemmed in
waits, ``Move(0, 0)``). ``independent`` planning is the baseline: every robot plans as if
alone (the same collision rule). With no claims, `ClaimAwareEIG` is `EIGPlanner` bit for
bit (a one-robot team plans as the single robot does).

**On a floor plan** (the views' `floor_plan` with walls; the open grid is unchanged, bit for
bit): a claimed look is a cell *in view* of a claimed path cell (THE visibility table,
`world.visibility`, line of sight), a claimed viewpoint of a candidate is one from which
the camera images it, and a possible discovery is missed by the claimed viewpoints that
image its cell. Moves stay those `FloorPlan.feasible_moves` allows: the claim-aware EIG
keeps the feasible paths of `EIGPlanner.score_paths`, the other planners plan on the map
themselves, and a wait is always feasible.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.spatial import SpatialBelief
from vlmsearch.errors import ConfigError
from vlmsearch.numerics import argmax_first
from vlmsearch.planning.base import AgentView, Planner, PlanResult, get_params
from vlmsearch.planning.eig import EIGPlanner
from vlmsearch.planning.navigation import walled_plan
from vlmsearch.planning.path_scores import PathScores
from vlmsearch.planning.paths import MOVE_OFFSETS
from vlmsearch.planning.spatial_eig import spatial_marginal_table
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.grid import Cell
from vlmsearch.world.visibility import Visibility, visibility

__all__ = ["ClaimAwareEIG", "Claims", "plan_team", "team_planner"]


@dataclass
class Claims:
    """What the paths chosen so far this step will gather: looks per cell, viewpoints.

    plan: the known map with walls (None: the open grid); its visibility table of radius
    `radius` says what a claimed path cell looks at.
    """

    shape: tuple[int, int]
    radius: int
    looks: NDArray[np.int64] = field(init=False)
    viewpoints: set[Cell] = field(default_factory=set)
    plan: FloorPlan | None = None

    def __post_init__(self) -> None:
        self.looks = np.zeros(self.shape, dtype=np.int64)

    @property
    def visibility(self) -> Visibility | None:
        """THE visibility table of the map (None on the open grid)."""
        return None if self.plan is None else visibility(self.plan, self.radius)

    def add_path(self, path: Sequence[Cell]) -> None:
        """Claim the looks (the footprint of radius R at every path cell; on a map, the cells
        in view) and viewpoints."""
        w, h = self.shape
        r = self.radius
        vis = self.visibility
        for x, y in path:
            if vis is None:
                self.looks[
                    max(0, x - r) : min(w, x + r + 1), max(0, y - r) : min(h, y + r + 1)
                ] += 1
            else:
                cells = vis.cells((x, y))
                self.looks[cells[:, 0], cells[:, 1]] += 1
            self.viewpoints.add((int(x), int(y)))

    @property
    def empty(self) -> bool:
        return not self.viewpoints


class ClaimAwareEIG(EIGPlanner):
    """`EIGPlanner` that values a path given the `claims` of the robots that planned before."""

    name = "eig"

    def reset(self) -> None:
        super().reset()
        self.claims: Claims | None = None
        self._true: AgentView | None = None

    def score_paths(self, view: AgentView, rng: np.random.Generator) -> PathScores:
        claims = self.claims
        if claims is None or claims.empty:
            self._true = None
            return super().score_paths(view, rng)
        self._true = view
        ri = int(view.sensor.imaging_radius)
        merged = dict(view.queried_from)
        vis = claims.visibility
        for c in view.semantic.candidate_ids:
            cell = (int(c[0]), int(c[1]))
            near = {
                v
                for v in claims.viewpoints
                if max(abs(v[0] - cell[0]), abs(v[1] - cell[1])) <= ri
                and (vis is None or vis.images(v, cell, ri))
            }
            if near:
                merged[cell] = merged.get(cell, frozenset()) | near
        cam = _camera_looks(claims, ri)
        p = np.asarray(view.spatial.p, dtype=np.float64)
        missed = p * (1.0 - view.sensor.p_detect) ** cam  # a discovery the others may not make
        sp = SpatialBelief(
            view.shape,
            view.spatial.n_candidates,
            view.sensor.p_detect,
            view.sensor.p_false_alarm,
            prior=missed,
        )
        try:
            return super().score_paths(replace(view, spatial=sp, queried_from=merged), rng)
        finally:
            self._true = None

    def _spatial_window(self, view: AgentView, h: int, pad: int) -> NDArray[np.float64]:
        true, claims = self._true, self.claims
        if true is None or claims is None:
            return super()._spatial_window(view, h, pad)
        x0, y0 = true.position
        side = 2 * pad + 1
        n = np.pad(claims.looks, pad)[x0 : x0 + side, y0 : y0 + side]
        if not n.any():
            return super()._spatial_window(true, h, pad)
        p = np.pad(np.asarray(true.spatial.p, dtype=np.float64), pad)[
            x0 : x0 + side, y0 : y0 + side
        ]
        table = spatial_marginal_table(
            p, h + int(n.max()), true.sensor.p_detect, true.sensor.p_false_alarm
        )
        k = n[None, :, :] + np.arange(h)[:, None, None]  # this robot's (k+1)-th look: Δ[n + k]
        return np.take_along_axis(table, k, axis=0)


def team_planner(planner: Planner) -> Planner:
    """The planner a robot of a team (K > 1) plans with: an `EIGPlanner` becomes its
    claim-aware twin with the same parameters (it plans around the paths and next cells
    of the robots before it, `plan_team`); any other planner plans alone, as given."""
    if type(planner) is EIGPlanner:
        if planner.search != "enumerate":  # claims re-score every path (`_masked_plan`)
            raise ConfigError(
                "a team plans with the claim-aware EIG, which enumerates paths: use "
                "eig (search=enumerate, H <= 7) with team.robots > 1, not eig:search=bnb"
            )
        return ClaimAwareEIG(**get_params(planner))
    return planner


def _camera_looks(claims: Claims, ri: int) -> NDArray[np.int64]:
    """Per cell, how many claimed viewpoints have it within the camera's range R_img (on a
    map: image it, in line of sight)."""
    w, h = claims.shape
    out = np.zeros((w, h), dtype=np.int64)
    vis = claims.visibility
    near = None if vis is None else np.abs(vis.offsets).max(axis=1) <= ri
    for x, y in claims.viewpoints:
        if vis is None or near is None:
            out[max(0, x - ri) : min(w, x + ri + 1), max(0, y - ri) : min(h, y + ri + 1)] += 1
        else:
            row = vis.mask[x, y] & near
            cells = vis.offsets[row] + np.array([x, y], dtype=np.int64)
            out[cells[:, 0], cells[:, 1]] += 1
    return out


def _masked_plan(
    planner: ClaimAwareEIG, view: AgentView, rng: np.random.Generator, forbidden: set[Cell]
) -> PlanResult:
    """`EIGPlanner.plan` restricted to paths whose first cell is not `forbidden`."""
    t0 = time.perf_counter()
    scores = planner.score_paths(view, rng)
    h = scores.horizon
    x0, y0 = view.position
    first_ok = np.array([(x0 + dx, y0 + dy) not in forbidden for dx, dy in MOVE_OFFSETS])
    allowed = scores.feasible & np.repeat(first_ok, 8 ** (h - 1))
    if not allowed.any():
        return PlanResult((0, 0), info={"plan_ms": (time.perf_counter() - t0) * 1e3, "wait": 1.0})
    best = argmax_first(scores.score, allowed)  # quantized, ties to the lowest (`numerics`)
    return scores.plan_result(view.position, best, t0)


def plan_team(
    planners: Sequence[Planner],
    views: Sequence[AgentView],
    rng: np.random.Generator,
    *,
    coordinated: bool = True,
    active: Sequence[bool] | None = None,
) -> list[PlanResult | None]:
    """Plan every active robot's next move in turn (sequential greedy; module docstring).

    `planners[i]` plans from `views[i]` (robot i's cell and the beliefs it plans on: the
    shared ones, or its own). Non-EIG planners plan alone (no claims); their first move is
    replaced by a wait when it would collide. Inactive robots (None) stay where they are.
    """
    k = len(views)
    act = list(active) if active is not None else [True] * k
    next_cells: list[Cell] = []
    results: list[PlanResult | None] = []
    claims = (
        Claims(views[0].shape, int(views[0].sensor.radius), plan=walled_plan(views[0]))
        if coordinated
        else None
    )
    for i, (planner, view) in enumerate(zip(planners, views, strict=True)):
        pos = (int(view.position[0]), int(view.position[1]))
        if not act[i]:
            results.append(None)
            next_cells.append(pos)
            continue
        forbidden = set(next_cells) | {
            (int(v.position[0]), int(v.position[1])) for v in views[i + 1 :]
        }
        if isinstance(planner, ClaimAwareEIG):
            planner.claims = claims
            res = _masked_plan(planner, view, rng, forbidden)
            planner.claims = None
        else:
            res = planner.plan(view, rng)
            if (pos[0] + res.move[0], pos[1] + res.move[1]) in forbidden:
                res = PlanResult((0, 0), res.path, {**res.info, "wait": 1.0})
        if claims is not None and res.path:
            claims.add_path(res.path)
        results.append(res)
        next_cells.append((pos[0] + res.move[0], pos[1] + res.move[1]))
    return results
