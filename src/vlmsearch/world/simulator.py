"""The simulated world of one episode: the seeded scenario, the sensor and the camera.

`World` holds the ground truth (`scenario`) and the random streams that turn it into
observations; only the environment (`vlmsearch.env.SearchEnv`) and evaluation code touch
it. `Task` is what the robot is told before it starts — grid bounds, start cell,
description, vocabulary and N — and nothing else.

**Random streams**: ``np.random.SeedSequence(seed)`` spawns independent streams for the
scenario, the sensor, the camera (blur + render jitter + noise), VLM sampling and the
planner. A view's blur, image and VLM seed are derived from (seed, candidate cell, that
candidate's view index), so every condition run with the same seed sees the same
environment and, as far as its path allows, the same images — and a replay can re-render
any view from the trace header (`World.view`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.world.attributes import Description
from vlmsearch.world.floorplan import FloorPlan, open_plan
from vlmsearch.world.grid import Cell
from vlmsearch.world.layout import Layout, world_layout
from vlmsearch.world.render import degrade, render
from vlmsearch.world.scenario import Candidate, Scenario, generate_scenario
from vlmsearch.world.sensor import OccupancyObservation, sense
from vlmsearch.world.visibility import Visibility, visibility
from vlmsearch.world.vocabulary import Vocabulary

__all__ = ["STREAMS", "Task", "World", "make_world"]

#: Spawn-key index of each random stream of an episode.
STREAMS = {"scenario": 0, "sensor": 1, "camera": 2, "vlm": 3, "planner": 4}


@dataclass(frozen=True)
class Task:
    """What the robot is told before it starts (no ground truth)."""

    shape: tuple[int, int]
    start: Cell
    description: Description
    vocabulary: Vocabulary
    n_total: int
    #: The known map (free cells, cell size): part of the task, the standard assumption of
    #: object search. None: the open grid of `shape`.
    floor_plan: FloorPlan | None = None

    @property
    def known_map(self) -> FloorPlan:
        """`floor_plan`, or the open grid of `shape`."""
        return self.floor_plan if self.floor_plan is not None else open_plan(self.shape)


class World:
    """The ground truth and the camera: only this side of the loop touches the scenario."""

    def __init__(self, preset: Preset, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        self.preset = preset
        self.seed = int(seed)
        self.streams = np.random.SeedSequence(self.seed).spawn(len(STREAMS))
        #: The floor plan (the start's free region) and the start (`world.layout`).
        self.layout: Layout = world_layout(preset)
        self.floor_plan: FloorPlan = self.layout.plan
        self.visibility: Visibility = visibility(self.floor_plan, preset.sensor.radius)
        self.scenario: Scenario = generate_scenario(
            preset.world,
            np.random.default_rng(self.streams[STREAMS["scenario"]]),
            None if preset.world.map is None else self.floor_plan,
        )
        self.occupancy = self.scenario.occupancy()
        self._by_cell: dict[Cell, Candidate] = {c.cell: c for c in self.scenario.candidates}
        self._sensor_rng = np.random.default_rng(self.streams[STREAMS["sensor"]])
        self._queries: dict[Cell, int] = {}

    def task(self) -> Task:
        s = self.scenario
        return Task(
            shape=s.shape,
            start=self.layout.start,
            description=s.description,
            vocabulary=s.vocabulary,
            n_total=len(s.candidates),
            floor_plan=None if self.preset.world.map is None else self.floor_plan,
        )

    def sense(self, position: Cell) -> OccupancyObservation:
        """One occupancy measurement from `position` (eq. 3–5's detection model) over the
        cells in view (line of sight on a floor plan, `world.visibility`)."""
        cells = None if self.preset.world.map is None else self.visibility.cells(position)
        return sense(self.occupancy, position, self.preset.sensor, self._sensor_rng, cells)

    def _stream(self, which: int, cell: Cell, index: int) -> np.random.SeedSequence:
        base = self.streams[which]
        return np.random.SeedSequence(base.entropy, spawn_key=(*base.spawn_key, *cell, index))

    def camera(self, cell: Cell, distance: int = 0) -> tuple[np.ndarray, float, int, int]:
        """(degraded image, blur, VLM seed, view index) of the next view of the object at `cell`,
        taken from Chebyshev `distance` (robot to object)."""
        index = self._queries.get(cell, 0)
        self._queries[cell] = index + 1
        image, blur, vlm_seed = self.view(cell, index, distance)
        return image, blur, vlm_seed, index

    def view(self, cell: Cell, index: int, distance: int = 0) -> tuple[np.ndarray, float, int]:
        """(degraded image, blur, VLM seed) of view `index` of the object at `cell`.

        The blur is min(1, b + ``blur.distance_slope`` · `distance`), b ~ U[low, high] drawn
        first from the view's camera stream (so distance 0, or slope 0, gives today's views).
        A pure function of (seed, cell, index, distance): no counter moves, so a replay can
        re-render what the camera showed at any query.
        """
        if isinstance(distance, bool) or not isinstance(distance, int | np.integer) or distance < 0:
            raise ConfigError(f"view distance must be a non-negative integer, got {distance!r}")
        cand = self._by_cell[cell]
        rng = np.random.default_rng(self._stream(STREAMS["camera"], cell, index))
        lo, hi = self.preset.blur.low, self.preset.blur.high
        blur = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        slope = self.preset.blur.distance_slope
        if slope > 0.0 and distance > 0:  # slope 0 or distance 0: the base draw, bit for bit
            blur = min(1.0, blur + slope * int(distance))
        image = render(
            cand.attribute_dict(), rng, size=self.preset.world.image_size, style=cand.style
        )
        image = degrade(image, blur, rng)
        vlm_stream = self._stream(STREAMS["vlm"], cell, index)
        vlm_seed = int(vlm_stream.generate_state(1)[0] & 0x7FFFFFFF)
        return image, blur, vlm_seed

    def planner_rng(self) -> np.random.Generator:
        """The planner's own stream (the world never reads it; seeded here for pairing)."""
        return np.random.default_rng(self.streams[STREAMS["planner"]])

    def candidate_id(self, cell: Cell | None) -> int | None:
        if cell is None:
            return None
        cand = self._by_cell.get((int(cell[0]), int(cell[1])))
        return None if cand is None else cand.id

    def close(self) -> None:
        """Free what the world holds (the grid world holds nothing; the 3D world its scene)."""

    def move(self, position: Cell, move: Cell) -> Cell:
        dx, dy = int(move[0]), int(move[1])
        if max(abs(dx), abs(dy)) > 1:
            raise ConfigError(f"illegal move {move!r}: not an 8-connected primitive")
        nxt = (position[0] + dx, position[1] + dy)
        w, h = self.scenario.shape
        if not (0 <= nxt[0] < w and 0 <= nxt[1] < h):
            raise ConfigError(f"illegal move {move!r} from {position}: leaves the grid")
        if (dx, dy) != (0, 0) and not self.floor_plan.can_move(position, (dx, dy)):
            what = "into a wall" if not self.floor_plan.is_free(nxt) else "between two walls"
            raise ConfigError(f"illegal move {move!r} from {position}: {what}")
        return nxt


def make_world(preset: Preset, seed: int) -> World:
    """The world of `preset`'s ``world.engine``: `World` for the grid, `world3d.World3D`
    (first-person MiniWorld senses, the ``3d`` extra) for ``miniworld``."""
    if preset.world.engine == "miniworld":
        from vlmsearch.world3d.world import World3D

        return World3D(preset, seed)
    return World(preset, seed)
