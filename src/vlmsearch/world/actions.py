"""The task's actions: the 8 moves of eq. 2 and the declaration of eq. 19.

Typed (`Move`, `Declare`) for agents written in Python, and an integer encoding for
Gymnasium: 0–7 the moves of `MOVES`, ``8 + y·W + x`` the declaration of cell (x, y).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.world.grid import Cell

#: The action encoding is part of the environment API: `vlmsearch.env` publishes these names
#: (their one home); the world defines them because its simulator applies them.
__all__: list[str] = []


#: The 8 motion primitives of eq. 2, in the order of the integer action encoding.
MOVES: tuple[Cell, ...] = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


@dataclass(frozen=True)
class Move:
    """Move the robot by (dx, dy), one of eq. 2's primitives."""

    dx: int
    dy: int


@dataclass(frozen=True)
class Declare:
    """Declare the candidate at `cell` the target and stop (eq. 19); None: nothing found."""

    cell: Cell | None


Action: TypeAlias = Move | Declare


def encode_action(action: Action, shape: tuple[int, int]) -> int:
    """The Gymnasium integer of a typed action (0–7 moves, 8 + y·W + x declarations)."""
    if isinstance(action, Move):
        return MOVES.index((int(action.dx), int(action.dy)))
    if action.cell is None:
        raise ConfigError("a declaration of no candidate has no integer encoding")
    return 8 + int(action.cell[1]) * shape[0] + int(action.cell[0])


def decode_action(action: Any, shape: tuple[int, int]) -> Action:
    """A typed action from a typed one or its Gymnasium integer; bad input raises ConfigError."""
    if isinstance(action, Move | Declare):
        return action
    if isinstance(action, bool) or not isinstance(action, int | np.integer):
        raise ConfigError(f"an action is a Move, a Declare or an integer, got {action!r}")
    a = int(action)
    w, h = shape
    if 0 <= a < len(MOVES):
        return Move(*MOVES[a])
    if len(MOVES) <= a < len(MOVES) + w * h:
        k = a - len(MOVES)
        return Declare((k % w, k // w))
    raise ConfigError(f"action {a} is outside 0..{len(MOVES) + w * h - 1}")
