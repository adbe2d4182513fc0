"""The planner protocol, the agent view a planner reads, and the registry of planners by name.

A planner sees only `AgentView` — the robot's cell, its beliefs and its own models (sensor,
semantic observation model, query policy) — never the world. One method varies per planner:
``plan(view, rng) -> PlanResult``. Planners are built by name: ``make_planner("eig",
alpha=0.5, beta=0.5)`` (constructors only store parameters, scikit-learn style).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.belief.semantic import SemanticBelief
from vlmsearch.belief.spatial import SpatialBelief
from vlmsearch.config import BlurConfig, SensorConfig
from vlmsearch.errors import ConfigError
from vlmsearch.planning.query_policy import EveryView, QueryPolicy
from vlmsearch.registry import Registry, parse_spec, signature_params

__all__ = [
    "check_horizon",
    "check_run_params",
    "parse_planner",
]

from vlmsearch.world.floorplan import FloorPlan, open_plan
from vlmsearch.world.grid import Cell  # re-exported: the cell type lives in the world layer


@dataclass(frozen=True)
class AgentView:
    """Everything a planner may read at one step (observations and the agent's own models).

    position:            robot cell r_t.
    shape:               grid (W, H) — known map bounds, not its content.
    step:                moves made so far.
    spatial, semantic:   the agent's beliefs (read-only use; semantic ids are cells).
    queried_from:        per candidate cell, robot cells it was already imaged from (queried,
                         or skipped by the query policy: the camera does not image it again
                         from there).
    sensor:              the agent's model of its occupancy sensor (radius, p_d, p_fa).
    observation_model:   the semantic observation model (VLM answers given truth and quality).
    horizon:             planning horizon H: in a run, the preset's ``search.horizon``
                         (its one home; a run's planner spec may not set it).
    requery_same_cell:   the query policy (False: no re-query from a cell already used).
    blur:                the agent's model of the camera blur: U[low, high] per view, plus
                         ``distance_slope`` per cell of viewing distance (the planner values
                         far looks by it; default: no distance blur).
    query_policy:        which views the agent queries (`planning.query_policy`, resolved for
                         this step); the semantic EIG counts only the looks it would spend.
    floor_plan:          the known map (`world.floorplan.FloorPlan`: free cells, motion rule;
                         its `world.visibility` table says what each pose sees); None: the
                         open grid of `shape` (every cell free), the paper's world.
    """

    position: Cell
    shape: tuple[int, int]
    step: int
    spatial: SpatialBelief
    semantic: SemanticBelief
    queried_from: Mapping[Cell, frozenset[Cell]]
    sensor: SensorConfig
    observation_model: SemanticObservationModel
    horizon: int = 5
    requery_same_cell: bool = False
    blur: BlurConfig = field(default_factory=BlurConfig)
    query_policy: QueryPolicy = field(default_factory=EveryView)
    floor_plan: FloorPlan | None = None

    @property
    def known_map(self) -> FloorPlan:
        """The known map: `floor_plan`, or the open grid of `shape`."""
        return self.floor_plan if self.floor_plan is not None else open_plan(self.shape)


@dataclass(frozen=True)
class PlanResult:
    """The planner's decision: the move to execute now and, optionally, the planned path.

    `move` is an 8-connected primitive of eq. 2 keeping the robot on the grid, or (0, 0)
    only when no move is feasible (a 1×1 grid). `path` lists the H planned cells (start
    excluded); `info` holds JSON-ready diagnostics (e.g. I_sp, I_sem, score).
    """

    move: Cell
    path: tuple[Cell, ...] = ()
    info: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Planner(Protocol):
    """What every planner implements (plus, optionally, ``get_params() -> dict``)."""

    name: str

    def reset(self) -> None:
        """Forget episode state (called once before an episode)."""

    def plan(self, view: AgentView, rng: np.random.Generator) -> PlanResult:
        """Choose the next move from what the agent knows."""
        ...


P = TypeVar("P")

#: Registered planners by name (entry-point group ``vlmsearch.planners``): each entry is a
#: class whose constructor takes the planner's parameters (scikit-learn style).
PLANNERS: Registry[Callable[..., Planner]] = Registry("planner", "vlmsearch.planners")


def register_planner(name: str) -> Callable[[type[P]], type[P]]:
    """Class decorator registering a planner under `name` (its constructor takes the params)."""
    return PLANNERS.register(name)  # type: ignore[no-any-return]


def planner_names() -> tuple[str, ...]:
    """Every registered planner, plugins from the ``vlmsearch.planners`` entry points included."""
    return PLANNERS.names()


def make_planner(name: str, **params: Any) -> Planner:
    """Build a registered planner; unknown names or parameters raise `ConfigError`.

    Values are converted by the constructor's annotations (``"0.5"`` parsed from a spec
    becomes a float where the parameter is a float).
    """
    return PLANNERS.make(name, **params)  # type: ignore[no-any-return]


def parse_planner(spec: str) -> tuple[str, dict[str, Any]]:
    """A planner spec (``planner.spec``: ``eig`` or ``eig:alpha=0.5:beta=0.5``) as (name,
    parameters checked against the constructor and converted by its annotations).

    Bare values fill the planner's ``spec_positional`` names (the older ``eig:0.5:0.5``).
    An unknown name lists the registered planners; a bad key or value raises `ConfigError`.
    """
    name = str(spec).split(":", 1)[0].strip().lower()
    cls = PLANNERS[name]
    parsed = parse_spec(str(spec), positional=tuple(getattr(cls, "spec_positional", ())))
    check_run_params(parsed.params, f"planner {str(spec).strip()!r}")
    return parsed.name, PLANNERS.check_params(parsed.name, parsed.params)


def check_run_params(params: Mapping[str, Any], where: str) -> None:
    """Refuse a planner parameter whose one home in a run is the preset (`ConfigError`).

    The horizon is ``search.horizon`` (what `AgentView.horizon` carries to every planner);
    a planner's own ``horizon`` is for a planner used on its own (tests, benchmarks), so a
    run's planner spec, condition or parameters may not set it a second way.
    """
    if "horizon" in params:
        raise ConfigError(
            f"{where}: the horizon is the preset's; use --set search.horizon="
            f"{params['horizon']} (search.horizon) instead of horizon= in a planner spec"
        )


#: The horizon a planner plans with when it declares no ``max_horizon`` (enumeration's).
DEFAULT_MAX_HORIZON = 7


def check_horizon(planner: Any, horizon: int, where: str = "search.horizon") -> None:
    """Refuse a horizon the planner cannot plan with (`ConfigError`, one line).

    A planner declares the largest H it plans with as ``max_horizon`` (`EIGPlanner`: 7 by
    enumeration, 10 with ``search=bnb``); one that declares none is held to 7, the limit
    every planner was written for.
    """
    top = int(getattr(planner, "max_horizon", DEFAULT_MAX_HORIZON))
    if int(horizon) > top:
        name = getattr(planner, "name", type(planner).__name__)
        hint = "; eig:search=bnb plans up to H = 10" if top < 10 else ""
        raise ConfigError(
            f"{where}={horizon} is out of range for the chosen search: {name} "
            f"({_search_label(planner)}) plans up to H = {top}{hint}"
        )


def _search_label(planner: Any) -> str:
    search = getattr(planner, "search", None)
    return f"search={search}" if search is not None else "its own search"


def get_params(planner: Any) -> dict[str, Any]:
    """The planner's constructor parameters and their current values (scikit-learn style).

    A planner may define its own ``get_params()``; otherwise every constructor parameter
    stored under the same attribute name is read. Labels, condition keys and reports read
    this, never a name string.
    """
    own = getattr(planner, "get_params", None)
    if callable(own):
        return dict(own())
    return {n: getattr(planner, n) for n in signature_params(type(planner)) if hasattr(planner, n)}
