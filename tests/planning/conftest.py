"""Shared fixtures of the planner tests: agent views with mid-episode beliefs, no world involved."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.belief.observation_model import SemanticObservationModel, default_observation_model
from vlmsearch.config import SensorConfig
from vlmsearch.planning import AgentView
from vlmsearch.world import PAPER_VOCABULARY, parse_description


@pytest.fixture(scope="session")
def obs_model() -> SemanticObservationModel:
    return default_observation_model(PAPER_VOCABULARY, 0)


@pytest.fixture(scope="session")
def make_view() -> Callable[..., AgentView]:
    """`make_view(model, seed, **options)` builds a mid-episode `AgentView`."""
    return mid_episode_view


def mid_episode_view(
    model: SemanticObservationModel,
    seed: int = 0,
    *,
    shape: tuple[int, int] = (20, 20),
    position: tuple[int, int] = (10, 10),
    n_known: int = 3,
    n_total: int = 10,
    explored: int = 40,
    horizon: int = 5,
    requery: bool = False,
    sensor: SensorConfig | None = None,
) -> AgentView:
    """A belief state after some exploration: random looks, a few candidates with evidence."""
    rng = np.random.default_rng(seed)
    sensor = sensor if sensor is not None else SensorConfig()
    sp = SpatialBelief(shape, n_total, sensor.p_detect, sensor.p_false_alarm)
    desc = parse_description("red striped triangle", PAPER_VOCABULARY)
    sem = SemanticBelief(PAPER_VOCABULARY, desc, n_total, model.weight)
    w, h = shape
    for _ in range(explored):
        x, y = int(rng.integers(w)), int(rng.integers(h))
        sp.update(np.array([[x, y]]), np.array([False]))
    queried: dict[tuple[int, int], frozenset[tuple[int, int]]] = {}
    cells = set()
    while len(cells) < n_known:
        cx = int(np.clip(position[0] + rng.integers(-4, 5), 0, w - 1))
        cy = int(np.clip(position[1] + rng.integers(-4, 5), 0, h - 1))
        cells.add((cx, cy))
    for c in sorted(cells):
        sp.update(np.array([c]), np.array([True]))
        for _ in range(int(rng.integers(1, 3))):
            dist = {f.name: rng.dirichlet(np.ones(f.k) * 2.0) for f in PAPER_VOCABULARY}
            sem.update(c, dist, float(rng.uniform(0.1, 0.9)))
        nb = (int(np.clip(c[0] + 1, 0, w - 1)), c[1])
        queried[c] = frozenset({nb, c})
    return AgentView(
        position=position,
        shape=shape,
        step=30,
        spatial=sp,
        semantic=sem,
        queried_from=queried,
        sensor=sensor,
        observation_model=model,
        horizon=horizon,
        requery_same_cell=requery,
    )
