"""The simulated world: vocabulary and descriptions, scenarios, rendering, sensing.

The world owns the ground truth; the agent only receives the observations the
sensor and camera functions return.
"""

from __future__ import annotations

from vlmsearch.world.attributes import (
    DEFAULT_VOCABULARY,
    PAPER_VOCABULARY,
    Description,
    get_vocabulary,
    parse_description,
)
from vlmsearch.world.render import blur_sigma, degrade, render
from vlmsearch.world.scenario import Candidate, Scenario, generate_scenario, is_hard_distractor
from vlmsearch.world.sensor import OccupancyObservation, footprint_cells, sense
from vlmsearch.world.vocabulary import AttributeFamily, Vocabulary

__all__ = [
    "DEFAULT_VOCABULARY",
    "PAPER_VOCABULARY",
    "AttributeFamily",
    "Candidate",
    "Description",
    "OccupancyObservation",
    "Scenario",
    "Vocabulary",
    "blur_sigma",
    "degrade",
    "footprint_cells",
    "generate_scenario",
    "get_vocabulary",
    "is_hard_distractor",
    "parse_description",
    "render",
    "sense",
]
