"""The environment API: `SearchEnv` (Gymnasium-style reset/step) between world and agent.

`SearchEnv` needs nothing beyond the core install; with the optional extra ``gym``,
importing this package also registers ``vlmsearch/TargetSearch-v0`` with Gymnasium
(`vlmsearch.env.gym.TargetSearchEnv`). The team of K robots is `vlmsearch.env.team.
TeamSearchEnv`, a PettingZoo parallel environment (a ``pettingzoo.ParallelEnv`` with the
optional extra ``multi``).
"""

from __future__ import annotations

from vlmsearch.env.core import SearchEnv, ViewLog
from vlmsearch.world.actions import MOVES, Action, Declare, Move, decode_action, encode_action

__all__ = [
    "MOVES",
    "Action",
    "Declare",
    "Move",
    "SearchEnv",
    "ViewLog",
    "decode_action",
    "encode_action",
]

try:  # register with Gymnasium where the optional extra is installed
    from vlmsearch.env.gym import register_envs
except ImportError:  # pragma: no cover - gymnasium not installed
    pass
else:
    register_envs()
