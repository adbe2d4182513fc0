"""Planning: feasible paths, spatial and semantic EIG, and planners registered by name.

`enumerate_paths` lists every H-step 8-connected path (eq. 1–2); `spatial_eig` and
`semantic_eig` compute eq. 13/16 and eq. 14/17; `make_planner("eig", alpha=, beta=)`,
`"random"` and `"coverage"` build the study's planners; `"eig-global"` adds macro-actions
past the horizon (docs/long_horizon.md); `"frontier"`, `"greedy"` and `"pouct"` (optional
extra ``pomdp``) are baselines from the field (docs/baselines.md).
"""

from __future__ import annotations

from vlmsearch.planning.base import (
    PLANNERS,
    AgentView,
    Planner,
    PlanResult,
    get_params,
    make_planner,
    planner_names,
    register_planner,
)
from vlmsearch.planning.baselines import CoveragePlanner, RandomPlanner, lawnmower_waypoints
from vlmsearch.planning.eig import EIGPlanner
from vlmsearch.planning.eig_global import GlobalEIGPlanner
from vlmsearch.planning.frontier import FrontierPlanner, GreedyPlanner
from vlmsearch.planning.path_scores import PathScores
from vlmsearch.planning.paths import MOVE_OFFSETS, enumerate_paths, feasible_moves
from vlmsearch.planning.pouct import POUCTPlanner
from vlmsearch.planning.semantic_eig import semantic_eig_path, semantic_eig_reference
from vlmsearch.planning.semantic_gain import SemanticGainModel
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.planning.spatial_eig import look_counts, spatial_eig_exact, spatial_eig_mc

__all__ = [
    "MOVE_OFFSETS",
    "PLANNERS",
    "AgentView",
    "CoveragePlanner",
    "EIGPlanner",
    "FrontierPlanner",
    "GlobalEIGPlanner",
    "GreedyPlanner",
    "POUCTPlanner",
    "PathScores",
    "PlanResult",
    "Planner",
    "RandomPlanner",
    "SemanticGainModel",
    "SemanticState",
    "enumerate_paths",
    "feasible_moves",
    "get_params",
    "lawnmower_waypoints",
    "look_counts",
    "make_planner",
    "planner_names",
    "register_planner",
    "semantic_eig_path",
    "semantic_eig_reference",
    "spatial_eig_exact",
    "spatial_eig_mc",
]
