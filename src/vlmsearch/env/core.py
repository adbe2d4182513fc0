"""`SearchEnv`: the search-and-identify task as a Gymnasium-style environment.

The environment is the only door between the world (ground truth) and an agent. An
agent sees observations — the robot's cell, the occupancy sensor's detections over its
footprint, and the camera views (images) of the detected objects within the camera's
range — and answers with an action: one of the 8 moves of eq. 2, or the declaration of
one discovered candidate (eq. 19). Nothing from the ground truth reaches the agent:
`info` carries only the step count and, once a declaration ends the episode, whether it
was correct.

**Observation** (a dict, Gymnasium style; `vlmsearch.env.gym` gives the spaces):

- ``position``: int64 (2,), the robot cell (x, y);
- ``detections``: int8 (W, H) indexed ``[x, y]``: -1 outside the sensor footprint (and, on
  a floor plan, on walls and behind them: `world.visibility`), 0 in view without a
  detection, 1 a detection (a real object or a false alarm, eq. 3–5);
- ``views``: a tuple of camera views, one per real object detected in view that lies within
  the camera's range (Chebyshev distance <= ``sensor.imaging_radius`` of the robot; the
  detection ``radius`` unless ``sensor.image_radius`` is shorter) and that the camera has
  not imaged from this robot cell before (unless ``search.requery_same_cell``):
  ``{"cell": int64 (2,), "image": uint8 (S, S, 3), "seed": int64 ()}``. A false alarm
  yields no view. The image is blurred at min(1, b + ``blur.distance_slope`` · d), b the
  view's Uniform[low, high] draw and d its Chebyshev distance from the robot. ``seed``
  seeds the agent's VLM sampling for that view, so paired runs ask identical questions.

**Actions**: `Move(dx, dy)` (an 8-connected step that stays on the grid and, on a floor
plan, ends on a free cell without squeezing diagonally between two walls; ``Move(0, 0)``
only where no step is feasible, a 1×1 grid), or `Declare(cell)` naming a cell the agent
holds a candidate at (``None`` declares nothing). The Gymnasium adapter encodes them as
integers: 0–7 the moves of `MOVES`, ``8 + y·W + x`` a declaration of cell (x, y).

**Episode end**: `Declare` terminates (reward +1 if the declared candidate is the target,
−1 otherwise); after ``search.t_max`` moves the episode is truncated (reward 0), with the
last observation still delivered so the agent can fuse it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vlmsearch.config import Preset, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.world.actions import Declare, decode_action
from vlmsearch.world.attributes import get_vocabulary, parse_description
from vlmsearch.world.grid import Cell
from vlmsearch.world.layout import world_layout
from vlmsearch.world.simulator import Task, World, make_world

__all__: list[str] = []


@dataclass(frozen=True)
class ViewLog:
    """What the camera did for one view (for recorders and evaluation; never the agent's)."""

    cell: Cell
    index: int
    blur: float
    seed: int
    #: Chebyshev distance from the robot to the object when the view was taken.
    distance: int = 0


def with_description(preset: Preset, description: str | None, vocabulary: str | None) -> Preset:
    """`preset` with a free-form target description and/or vocabulary, checked now."""
    world: dict[str, Any] = {}
    if vocabulary is not None:
        world["vocabulary"] = vocabulary
    if description is not None:
        world["description"] = description
    if not world:
        return preset
    p = preset.with_overrides(world=world)
    vocab = get_vocabulary(p.world.vocabulary)
    if p.world.description is not None:
        parse_description(p.world.description, vocab)  # a bad description fails here
    return p


class SearchEnv:
    """One search-and-identify episode over a preset (see the module docstring).

    Parameters
    ----------
    preset:  the experiment setting (a `Preset` or a preset name); its world, sensor, blur
             and search sections fix the task; ``search.t_max`` truncates.
    seed:    default seed for `reset` (None: `reset` must be given one, or 0 is used).
    description, vocabulary: a free-form target description ("a reddish star that is not
             dotted") and a vocabulary (name or .toml file) replacing the preset's; checked
             here, so a bad one fails at construction.
    blocked_moves: what a move the world does not allow (off the grid, into a wall, between
             two walls) does: ``"raise"`` (default: `ConfigError`, our agents never make one)
             or ``"stay"`` (the robot stays, the step counts, it senses again and ``info``
             says ``"blocked": True`` — the Gymnasium adapter's choice, where a learner's
             random action may bump into a wall).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        preset: Preset | str = "paper",
        *,
        seed: int | None = None,
        render_mode: str | None = None,
        description: str | None = None,
        vocabulary: str | None = None,
        blocked_moves: str = "raise",
    ) -> None:
        if blocked_moves not in ("raise", "stay"):
            raise ConfigError(f"blocked_moves must be 'raise' or 'stay', got {blocked_moves!r}")
        self.blocked_moves = blocked_moves
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        self.preset = with_description(self.preset, description, vocabulary)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._default_seed = seed
        self._world: World | None = None
        self.position: Cell = world_layout(self.preset).start  # a bad map fails here
        self.steps = 0
        self.target_seen = False
        self.declared: Cell | None = None
        self.done = False
        self._imaged_from: dict[Cell, set[Cell]] = {}
        self._last_views: tuple[ViewLog, ...] = ()
        self._last_objects: tuple[Cell, ...] = ()
        self._trail: list[Cell] = []

    # -- the Gymnasium-style API ----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode: build the seeded world, sense from the start cell."""
        if options:
            raise ConfigError(f"SearchEnv.reset takes no options, got {sorted(options)}")
        s = seed if seed is not None else self._default_seed
        if self._world is not None:
            self._world.close()
        self._world = make_world(self.preset, 0 if s is None else s)
        self.position = self._world.task().start
        self.steps = 0
        self.target_seen = False
        self.declared = None
        self.done = False
        self._imaged_from = {}
        self._trail = [self.position]
        return self._observe(), self._info()

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Apply a move or a declaration; return (obs, reward, terminated, truncated, info)."""
        world = self._require_world()
        if self.done:
            raise ConfigError("the episode is over: call reset() first")
        act = decode_action(action, world.scenario.shape)
        if isinstance(act, Declare):
            self.done = True
            self.declared = None if act.cell is None else (int(act.cell[0]), int(act.cell[1]))
            correct = self.declared is not None and (
                world.candidate_id(self.declared) == world.scenario.target_id
            )
            self._last_views = ()
            self._last_objects = ()
            obs = self._empty_observation()
            return (
                obs,
                (1.0 if correct else -1.0),
                True,
                False,
                {**self._info(), "correct": correct},
            )
        move = (int(act.dx), int(act.dy))
        blocked = False
        if move == (0, 0):
            if self._feasible_moves():
                raise ConfigError("Move(0, 0) is allowed only where no move is feasible")
        elif self.blocked_moves == "stay" and move not in self._feasible_moves():
            blocked = True  # the robot stays where it is; the step still counts
        else:
            self.position = world.move(self.position, move)
        self.steps += 1
        self._trail.append(self.position)
        obs = self._observe()
        truncated = self.steps >= self.preset.search.t_max
        self.done = truncated
        info = self._info()
        if self.blocked_moves == "stay":
            info["blocked"] = blocked
        return obs, 0.0, False, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB picture of the map (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        from vlmsearch.env.render import render_map

        world = self._require_world()
        return render_map(world, self.position, self._trail, self.preset.sensor.radius)

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
        self._world = None

    # -- what the agent is told and what evaluation may read -----------------------------------

    @property
    def task(self) -> Task:
        """The task statement the agent starts from (grid, start, description, N)."""
        return self._require_world().task()

    @property
    def world(self) -> World:
        """The ground truth — for evaluation, recorders and rendering only, never an agent."""
        return self._require_world()

    @property
    def last_object_cells(self) -> tuple[Cell, ...]:
        """Real objects the sensor detected at the last observation (imaged or not): recorders."""
        return self._last_objects

    @property
    def last_views(self) -> tuple[ViewLog, ...]:
        """Camera details of the last observation's views (blur, view index): recorders only."""
        return self._last_views

    # -- internals --------------------------------------------------------------------------------

    def _require_world(self) -> World:
        if self._world is None:
            raise ConfigError("call reset() before using the environment")
        return self._world

    def _feasible_moves(self) -> list[Cell]:
        """The moves of `MOVES` the world allows here (on the map, no wall, no squeeze)."""
        return list(self._require_world().floor_plan.feasible_moves(self.position))

    def _info(self) -> dict[str, Any]:
        return {"steps": self.steps}

    def _empty_observation(self) -> dict[str, Any]:
        w, h = self._require_world().scenario.shape
        return {
            "position": np.asarray(self.position, dtype=np.int64),
            "detections": np.full((w, h), -1, dtype=np.int8),
            "views": (),
        }

    def _observe(self) -> dict[str, Any]:
        obs, logs, objects, seen = observe_from(
            self._require_world(), self.preset, self.position, self._imaged_from
        )
        self.target_seen |= seen
        self._last_views = logs
        self._last_objects = objects
        return obs


def observe_from(
    world: World,
    preset: Preset,
    position: Cell,
    imaged_from: dict[Cell, set[Cell]],
) -> tuple[dict[str, Any], tuple[ViewLog, ...], Any, bool]:
    """One robot's observation at `position`: its occupancy detections and the camera views
    of the detected objects within the imaging range it has not imaged from there (unless
    ``requery_same_cell``). `imaged_from` (object cell -> robot cells) is that robot's camera
    memory and is updated. Returns (observation, view logs, detected object cells, whether
    the target was imaged)."""
    occ = world.sense(position)
    det = np.full(world.scenario.shape, -1, dtype=np.int8)
    det[occ.cells[:, 0], occ.cells[:, 1]] = occ.detected.astype(np.int8)
    views = []
    logs = []
    requery = preset.search.requery_same_cell
    reach = preset.sensor.imaging_radius
    x0, y0 = position
    target_seen = False
    for cell in occ.object_cells:
        distance = int(max(abs(cell[0] - x0), abs(cell[1] - y0)))
        if distance > reach:
            continue  # detected, but beyond the camera's range: no view
        seen_from = imaged_from.setdefault(cell, set())
        if not requery and position in seen_from:
            continue
        seen_from.add(position)
        image, blur, vlm_seed, index = world.camera(cell, distance)
        target_seen |= cell == world.scenario.target.cell
        views.append(
            {
                "cell": np.asarray(cell, dtype=np.int64),
                "image": image,
                "seed": np.asarray(vlm_seed, dtype=np.int64),
            }
        )
        logs.append(ViewLog(cell, index, blur, vlm_seed, distance))
    obs = {
        "position": np.asarray(position, dtype=np.int64),
        "detections": det,
        "views": tuple(views),
    }
    return obs, tuple(logs), occ.object_cells, target_seen
