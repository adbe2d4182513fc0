"""Teams of robots sharing one spatial–semantic belief (docs/team.md).

`TeamAgent` holds the team's beliefs under a sharing policy (``team.sharing``: full, none,
periodic:M, `team.sharing`) and a per-step query budget (``team.max_queries_per_step``,
`team.budget`), plans with sequential greedy or independent EIG (`planning.coordinated`)
and acts on `env.team.TeamSearchEnv`; the episode loop is `episode.run_episode` (any K).
"""

from __future__ import annotations

from vlmsearch.team.agent import TeamAgent
from vlmsearch.team.budget import QueryBudget, SharedBudget, Unlimited, make_budget
from vlmsearch.team.sharing import (
    Brain,
    Evidence,
    FullSharing,
    NoSharing,
    PeriodicSharing,
    SharingPolicy,
    make_sharing,
)

__all__ = [
    "Brain",
    "Evidence",
    "FullSharing",
    "NoSharing",
    "PeriodicSharing",
    "QueryBudget",
    "SharedBudget",
    "SharingPolicy",
    "TeamAgent",
    "Unlimited",
    "make_budget",
    "make_sharing",
]
