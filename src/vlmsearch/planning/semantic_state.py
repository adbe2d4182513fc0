"""What semantic EIG reads from the agent (`SemanticState`) and the description weights.

Split from `planning.semantic_gain` (which re-exports these names) to keep modules small:
the state is pure data read from a `SemanticBelief`; `target_weights` gives Π_a D_a(c_a),
the weighted-description form of eq. 9, per combination of described values.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.belief.count import Undiscovered
from vlmsearch.belief.identity import odds_from_log_evidence
from vlmsearch.belief.semantic import SemanticBelief
from vlmsearch.errors import ConfigError
from vlmsearch.world.attributes import Target
from vlmsearch.world.grid import Cell, as_cell

__all__ = [
    "acceptable_values",
    "normalize_targets",
    "target_weights",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SemanticState:
    """What semantic EIG reads from the agent: no ground truth, only fused evidence.

    cells:          (N_t,) discovered candidates' cells, in belief row order (ids are cells).
    log_evidence:   per described attribute, (N_t, K_a) Λ arrays (eq. 7).
    attributes:     the described attributes A_D; `targets` the index of d_a in V_a, or the
                    weights D_a over V_a of a weighted description.
    queried_from:   per candidate, the robot cells it was already queried from.
    undiscovered:   the undiscovered block of an uncertain count (`belief.count`): eq. 10–12
                    then use its mass m and correction c, and a discovery moves them to
                    (m_next, c_next); None: the point mass n_total − N_t (the paper's).
    """

    cells: tuple[Cell, ...]
    log_evidence: tuple[FloatArray, ...]
    attributes: tuple[str, ...]
    targets: tuple[Target, ...]
    n_total: int
    queried_from: tuple[frozenset[Cell], ...] = ()
    undiscovered: Undiscovered | None = None

    def __post_init__(self) -> None:
        if not self.queried_from:
            object.__setattr__(self, "queried_from", tuple(frozenset() for _ in self.cells))
        if len(self.queried_from) != len(self.cells):
            raise ConfigError("need one queried-from set per discovered candidate")

    @classmethod
    def from_belief(
        cls, belief: SemanticBelief, queried_from: Mapping[Cell, frozenset[Cell]] | None = None
    ) -> SemanticState:
        """Read a `SemanticBelief` whose candidate ids are their cells (x, y)."""
        cells = tuple(as_cell(c) for c in belief.candidate_ids)
        q = queried_from or {}
        return cls(
            cells=cells,
            log_evidence=tuple(np.asarray(a) for a in belief.described_log_evidence()),
            attributes=belief.described_attributes,
            targets=belief.described_targets,
            n_total=belief.n_effective,
            queried_from=tuple(frozenset(q.get(c, frozenset())) for c in cells),
            undiscovered=belief.undiscovered,
        )

    @property
    def n_discovered(self) -> int:
        return len(self.cells)

    def odds(self) -> FloatArray:
        """Odds o_j = μ_j / (1 − μ_j) of the discovered candidates (eq. 9–10)."""
        if not self.cells:
            return np.zeros(0)
        return odds_from_log_evidence(self.log_evidence, self.targets)


def normalize_targets(targets: Sequence[Target]) -> tuple[Target, ...]:
    """Indices as ints, weight vectors as float tuples (hashable, for the cache keys)."""
    return tuple(
        int(t) if isinstance(t, (int, np.integer)) else tuple(float(x) for x in t) for t in targets
    )


def acceptable_values(ks: Sequence[int], targets: Sequence[Target]) -> list[NDArray[np.bool_]]:
    """Per described attribute, which of its K values the description accepts (D_a > 0).

    A combination is acceptable (`target_weights` > 0) exactly when each of its values is.
    """
    return [
        np.arange(k) == int(t) if isinstance(t, (int, np.integer)) else np.asarray(t) > 0.0
        for k, t in zip(ks, targets, strict=True)
    ]


def target_weights(combos: NDArray[np.int64], targets: Sequence[Target]) -> FloatArray:
    """Π_a D_a(c_a) for every combination row of the described attributes (crisp: 0 or 1)."""
    w = np.ones(len(combos))
    for i, t in enumerate(targets):
        if isinstance(t, (int, np.integer)):
            w = w * (combos[:, i] == int(t))
        else:
            w = w * np.asarray(t, dtype=np.float64)[combos[:, i]]
    return w
