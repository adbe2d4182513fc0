"""Fixtures of the 3D world's tests: the engine (skipped, with the reason, only where the
``3d`` extra or a system library is missing; .ci/run installs both and sets
``VLMSEARCH_REQUIRE_3D=1``, under which a missing engine fails the tests instead of
skipping them) and a few scenes."""

from __future__ import annotations

import os
from collections.abc import Iterator
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.errors import Engine3DError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import parse_text_map
from vlmsearch.world3d.scene import Candidate3D, Scene3D, build_scene


@pytest.fixture(scope="session")
def engine() -> ModuleType:
    from vlmsearch.world3d.headless import load_miniworld

    try:
        return load_miniworld()
    except Engine3DError as exc:
        if os.environ.get("VLMSEARCH_REQUIRE_3D") == "1":  # CI: rendering tests never skip
            pytest.fail(f"the 3D engine cannot start, and VLMSEARCH_REQUIRE_3D=1: {exc}")
        pytest.skip(f"the 3D engine cannot start here: {exc}")


#: A 7x5 map (first line the top row, y = 4): a wall segment x = 3, y = 1..3.
WALLED = """\
.......
...#...
...#...
...#...
.......
"""


@pytest.fixture(scope="session")
def walled_plan() -> FloorPlan:
    return parse_text_map(WALLED, name="walled")


@pytest.fixture(scope="module")
def open_scene(engine: ModuleType) -> Iterator[Scene3D]:
    """A 10x10 open grid with a red box at (7, 5) and a green ball at (2, 8)."""
    cands = [Candidate3D((7, 5), "box", "red"), Candidate3D((2, 8), "ball", "green")]
    scene = build_scene(FloorPlan.open(10, 10), cands, rng=np.random.default_rng(0))
    yield scene
    scene.close()
