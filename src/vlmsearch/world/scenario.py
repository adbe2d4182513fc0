"""Seeded scenario generation: grid, candidates, one target, hard distractors (paper §V-B).

A *hard distractor* shares at least one described attribute with the target and
differs on at least one described attribute, so no single attribute identifies
the target. `hard_fraction` of the distractors are hard; the rest are random
objects that do not match the description.

With `WorldConfig.appearance_jitter` > 0 every candidate also gets a persistent appearance
(`Candidate.style`, `render.draw_style`) from its own stream, derived from the scenario
generator's seed and the candidate id (`style_rng`): no draw of the scenario itself moves,
so positions, attributes and the target are those of jitter 0.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vlmsearch.config import WorldConfig
from vlmsearch.errors import ScenarioError
from vlmsearch.world.attributes import Description, get_vocabulary, parse_description
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.render import DEFAULT_STYLE, Style, draw_style
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "style_rng",
]

#: Spawn-key element under the scenario generator's seed that marks the style streams.
STYLE_SPAWN_KEY = 0x5354594C  # "STYL"


@dataclass(frozen=True)
class Candidate:
    """One object in the world (ground truth: only the world and evaluation see it)."""

    id: int
    x: int
    y: int
    attributes: tuple[tuple[str, str], ...]
    #: Persistent appearance (hue turn in degrees, size factor) kept in every view.
    style: Style = DEFAULT_STYLE

    @property
    def cell(self) -> tuple[int, int]:
        return (self.x, self.y)

    def attribute_dict(self) -> dict[str, str]:
        return dict(self.attributes)


@dataclass(frozen=True)
class Scenario:
    """The true state of one environment."""

    width: int
    height: int
    vocabulary: Vocabulary
    description: Description
    target_id: int
    candidates: tuple[Candidate, ...]
    #: The floor plan's name (``builtin:office``, a path); None on the open grid.
    map: str | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def target(self) -> Candidate:
        return self.candidates[self.target_id]

    def occupancy(self) -> np.ndarray:
        """Boolean (W, H) map of occupied cells (M in eq. 3)."""
        occ = np.zeros((self.width, self.height), dtype=bool)
        for c in self.candidates:
            occ[c.x, c.y] = True
        return occ

    def candidate_at(self, cell: tuple[int, int]) -> Candidate | None:
        for c in self.candidates:
            if c.cell == (int(cell[0]), int(cell[1])):
                return c
        return None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "width": self.width,
            "height": self.height,
            "vocabulary": self.vocabulary.name,
            "description": self.description.text(),
            "target_id": self.target_id,
            "candidates": [_candidate_dict(c) for c in self.candidates],
        }
        if self.map is not None:  # only on a map: open-grid scenarios keep their old dict
            d["map"] = self.map
        return d

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)


def _candidate_dict(c: Candidate) -> dict[str, Any]:
    d: dict[str, Any] = {"id": c.id, "x": c.x, "y": c.y, "attributes": c.attribute_dict()}
    if c.style != DEFAULT_STYLE:  # only when styled: unstyled scenarios keep their old dict
        d["style"] = list(c.style)
    return d


def style_rng(rng: np.random.Generator, candidate_id: int) -> np.random.Generator:
    """The stream of one candidate's style, independent of every draw `rng` makes.

    Derived from the seed sequence `rng` was built from (its entropy and spawn key, extended
    by `STYLE_SPAWN_KEY` and the candidate id), so it draws nothing from `rng`; a generator
    without a seed sequence falls back to a digest of its current state (read, not moved).
    """
    seq = getattr(rng.bit_generator, "seed_seq", None)
    if isinstance(seq, np.random.SeedSequence):
        entropy, key = seq.entropy, tuple(seq.spawn_key)
    else:
        digest = hashlib.sha256(repr(rng.bit_generator.state).encode()).digest()
        entropy, key = int.from_bytes(digest[:16], "little"), ()
    child = np.random.SeedSequence(entropy, spawn_key=(*key, STYLE_SPAWN_KEY, int(candidate_id)))
    return np.random.default_rng(child)


def is_hard_distractor(
    attributes: dict[str, str], target: dict[str, str], description: Description
) -> bool:
    """Shares >= 1 described attribute with the target and differs on >= 1."""
    described = description.described
    same = sum(attributes[a] == target[a] for a in described)
    return 0 < same < len(described)


def _combinations(vocabulary: Vocabulary) -> list[dict[str, str]]:
    names = vocabulary.attribute_names
    return [
        dict(zip(names, vals, strict=True))
        for vals in itertools.product(*(f.values for f in vocabulary.families))
    ]


def _draw(pool: list[dict[str, str]], n: int, rng: np.random.Generator) -> list[dict[str, str]]:
    """n draws from pool: distinct while the pool allows, then with replacement."""
    if n <= 0:
        return []
    if n <= len(pool):
        idx = rng.choice(len(pool), size=n, replace=False)
    else:
        idx = np.concatenate(
            [rng.permutation(len(pool)), rng.integers(0, len(pool), n - len(pool))]
        )
    return [pool[int(i)] for i in idx]


def generate_scenario(
    config: WorldConfig, rng: np.random.Generator, plan: FloorPlan | None = None
) -> Scenario:
    """Draw one environment: distinct cells, one target matching the description, distractors.

    On a floor plan (`plan`, `world.layout`) the candidates lie on distinct free cells of it,
    drawn like the open grid's cells (one `rng.choice` over the free cells in x-major
    order), so the open plan draws exactly the cells of before; the grid is the plan's.

    With `config.n_candidates_range` = (LO, HI) the count N is drawn uniformly from LO..HI
    first (one draw of `rng`); otherwise N = `config.n_candidates` and no draw is added, so
    fixed-N scenarios are unchanged. When `config.description` is None a full description
    (every attribute) is sampled uniformly. A free-form description is parsed
    (`world.parser`); the target is drawn among the objects it accepts, with probability
    proportional to Π_a D_a(value) (uniform for a crisp or an or/not description),
    attributes it leaves free uniformly. Distractors are objects it does not accept; a hard
    one shares >= 1 described attribute value with the target. With
    `config.appearance_jitter` > 0 each candidate gets a style
    (`style_rng`, `render.draw_style`) that leaves every other draw unchanged. Raises
    `ScenarioError` for impossible requests.
    """
    vocab = get_vocabulary(config.vocabulary)
    free = None if plan is None or plan.is_open else plan.free_cells()
    width, height = (config.width, config.height) if plan is None else plan.shape
    n_cells = width * height if free is None else len(free)
    if config.n_candidates_range is not None:  # N drawn first, from the scenario stream
        lo, hi = config.n_candidates_range
        n_drawn = int(rng.integers(lo, hi + 1))
        config = replace(config, n_candidates=n_drawn, n_candidates_range=None)
    if config.n_candidates > n_cells:
        where = f"a {width}x{height} grid" if free is None else f"{n_cells} free cells"
        raise ScenarioError(f"{config.n_candidates} candidates do not fit on {where}")
    combos = _combinations(vocab)
    if config.description is None:
        target = combos[int(rng.integers(len(combos)))]
        description = Description.from_mapping(target, vocab)
    else:
        description = parse_description(config.description, vocab)
        matching = [c for c in combos if description.matches(c)]
        w = np.array([math.prod(description.weight(a, c[a]) for a in c) for c in matching])
        if np.all(w == w[0]):  # every acceptable object equally likely (crisp: as before)
            target = matching[int(rng.integers(len(matching)))]
        else:  # a hedged description: the target drawn with probability ∝ Π_a D_a(value)
            target = matching[int(rng.choice(len(matching), p=w / w.sum()))]

    n_distractors = config.n_candidates - 1
    n_hard = round(config.hard_fraction * n_distractors)
    non_matching = [c for c in combos if not description.matches(c)]
    hard_pool = [c for c in non_matching if is_hard_distractor(c, target, description)]
    if n_hard > 0 and not hard_pool:
        raise ScenarioError(
            f"no hard distractor exists for {description.text()!r}: a hard distractor must share "
            "one described attribute and differ on another, so describe at least two attributes "
            "or lower hard_fraction"
        )
    if n_distractors - n_hard > 0 and not non_matching:
        raise ScenarioError(f"every object matches {description.text()!r}; no distractor possible")
    distractors = _draw(hard_pool, n_hard, rng) + _draw(non_matching, n_distractors - n_hard, rng)

    objects = [target, *distractors]
    order = rng.permutation(config.n_candidates)  # shuffle ids so the target id is random
    cells = rng.choice(n_cells, size=config.n_candidates, replace=False)
    names = vocab.attribute_names
    candidates: list[Candidate | None] = [None] * config.n_candidates
    for obj_index, cand_id in enumerate(order):
        cell = int(cells[obj_index])
        if free is None:
            x, y = cell // height, cell % height
        else:
            x, y = int(free[cell, 0]), int(free[cell, 1])
        attrs = objects[obj_index]
        candidates[int(cand_id)] = Candidate(
            id=int(cand_id),
            x=x,
            y=y,
            attributes=tuple((a, attrs[a]) for a in names),
        )
    final = tuple(c for c in candidates if c is not None)
    if config.appearance_jitter > 0.0:
        final = tuple(
            replace(c, style=draw_style(config.appearance_jitter, style_rng(rng, c.id)))
            for c in final
        )
    return Scenario(
        width=width,
        height=height,
        vocabulary=vocab,
        description=description,
        target_id=int(order[0]),
        candidates=final,
        map=None if plan is None else plan.name,
    )
