"""Grid vocabulary shared by every layer: a cell of the search lattice is an (x, y) pair.

Candidates are named by their cell everywhere the agent reasons about them (the semantic
belief's ids, the planner's state, the declaration), so the type lives at the bottom layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import SupportsIndex

__all__ = ["Cell", "as_cell"]

#: A cell (x, y) of the W×H lattice, 0-based, x along the first array axis.
Cell = tuple[int, int]


def as_cell(cell: Sequence[SupportsIndex]) -> Cell:
    """(x, y) as plain Python ints, from any pair (a tuple of numpy ints, a list, an array)."""
    return (int(cell[0]), int(cell[1]))
