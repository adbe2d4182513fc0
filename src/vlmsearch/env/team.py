"""`TeamSearchEnv`: K robots in one search-and-identify episode, a parallel multi-agent API.

It is a PettingZoo *parallel* environment (``agents``, ``possible_agents``,
``reset(seed, options) -> (observations, infos)``, ``step(actions) -> (observations,
rewards, terminations, truncations, infos)``, all dicts keyed by robot name ``robot_0`` ...,
``observation_space(agent)``/``action_space(agent)``, ``unwrapped``) and passes PettingZoo's
own ``pettingzoo.test.parallel_api_test``. With the optional extra ``multi`` (``pip install
'vlmsearch[multi]'``) it is a ``pettingzoo.ParallelEnv``; without it the same class works
alone (the spaces need gymnasium, the extra ``gym``). Each robot's observation is exactly
`SearchEnv`'s (its cell, its sensor's detections, its camera's views; the spaces of
`env.gym.search_spaces`); its action is a `Move`, a `Declare` or the same integer encoding
(``Discrete(8 + W·H)``); on a map every robot's observation also holds ``free_map``, the
known floor plan (`env.gym.search_spaces`).
`Move(0, 0)` (wait) is allowed in a team: a robot may be hemmed in.
``reset``'s `options` are accepted (PettingZoo's API) and unused.

**A team step**: the robots' moves are simultaneous; a robot whose target cell another
robot ends in stays put (`world.team.resolve_moves`, reported as ``info["blocked"]``), so
no two robots ever share a cell. Then every robot senses, robot 0 first (one sensor
stream; the camera's view counter is shared, so each view of an object is a fresh one).
A robot's camera does not image an object again from a cell *it* imaged it from.
Any robot's `Declare` ends the episode for all (reward ±1 as in `SearchEnv`); after
``search.t_max`` team steps the episode is truncated.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from vlmsearch.config import Preset, get_preset
from vlmsearch.env.core import ViewLog, observe_from
from vlmsearch.errors import ConfigError
from vlmsearch.world.actions import Declare, decode_action
from vlmsearch.world.grid import Cell
from vlmsearch.world.simulator import Task, World, make_world
from vlmsearch.world.team import resolve_moves, team_starts

__all__ = ["TeamSearchEnv", "robot_name"]

try:  # a real PettingZoo environment where the optional extra is installed
    from pettingzoo import ParallelEnv as _ParallelBase
except ImportError:  # pragma: no cover - pettingzoo not installed
    _ParallelBase = object


def robot_name(i: int) -> str:
    """The API name of robot `i` (``robot_0`` ...)."""
    return f"robot_{i}"


class TeamSearchEnv(_ParallelBase):  # type: ignore[misc,valid-type]
    """K robots (``preset.team.robots``) searching one world; see the module docstring."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "vlmsearch_team_v0",
        "is_parallelizable": True,
        "render_modes": [],
    }

    def __init__(self, preset: Preset | str = "paper", *, seed: int | None = None) -> None:
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        self.starts: tuple[Cell, ...] = team_starts(self.preset)
        self.possible_agents = [robot_name(i) for i in range(len(self.starts))]
        self.agents: list[str] = []
        self._default_seed = seed
        self._world: World | None = None
        self.positions: list[Cell] = list(self.starts)
        self.steps = 0
        self.target_seen = False
        self.declared: Cell | None = None
        self.declared_by: int | None = None
        self.done = False
        self.trails: list[list[Cell]] = [[c] for c in self.starts]
        self._imaged_from: list[dict[Cell, set[Cell]]] = []
        self.last_views: list[tuple[ViewLog, ...]] = []
        self.last_object_cells: list[tuple[Cell, ...]] = []
        self._spaces: tuple[Any, Any] | None = None
        self._free_map: np.ndarray | None = None

    @property
    def n_robots(self) -> int:
        return len(self.starts)

    @property
    def unwrapped(self) -> TeamSearchEnv:
        return self

    def observation_space(self, agent: str) -> Any:
        """A robot's observation space (one object for every robot: `env.gym.search_spaces`)."""
        self._check_agent(agent)
        return self._robot_spaces()[0]

    def action_space(self, agent: str) -> Any:
        """A robot's action space, ``Discrete(8 + W·H)`` (one object for every robot)."""
        self._check_agent(agent)
        return self._robot_spaces()[1]

    def _robot_spaces(self) -> tuple[Any, Any]:
        if self._spaces is None:
            from vlmsearch.env.gym import search_spaces  # needs gymnasium (extra ``gym``)

            self._spaces = search_spaces(self.preset)
        return self._spaces

    def _check_agent(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise ConfigError(f"unknown robot {agent!r}; this team has {self.possible_agents}")

    # -- the parallel API -------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
        """Build the seeded world, place the robots, sense from every start cell."""
        s = seed if seed is not None else self._default_seed
        if self._world is not None:
            self._world.close()
        self._world = make_world(self.preset, 0 if s is None else s)
        self.positions = list(self.starts)
        self.agents = list(self.possible_agents)
        self.steps = 0
        self.target_seen = False
        self.declared = None
        self.declared_by = None
        self.done = False
        self.trails = [[c] for c in self.starts]
        self._imaged_from = [{} for _ in self.starts]
        self.last_views = [() for _ in self.starts]
        self.last_object_cells = [() for _ in self.starts]
        obs = {robot_name(i): self._observe(i) for i in range(self.n_robots)}
        return obs, {a: self._info() for a in self.agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict[str, Any], ...]:
        """One team step: (observations, rewards, terminations, truncations, infos)."""
        world = self.world
        if self.done:
            raise ConfigError("the episode is over: call reset() first")
        missing = sorted(set(self.agents) - set(actions))
        extra = sorted(set(actions) - set(self.agents))
        if missing or extra:
            raise ConfigError(f"one action per robot: missing {missing}, unknown {extra}")
        acts = [
            decode_action(actions[robot_name(i)], world.scenario.shape)
            for i in range(self.n_robots)
        ]
        for i, act in enumerate(acts):
            if isinstance(act, Declare):  # the first declaring robot ends the episode
                return self._declare(i, act)
        targets = [world.move(self.positions[i], (a.dx, a.dy)) for i, a in enumerate(acts)]  # type: ignore[union-attr]
        new, blocked = resolve_moves(self.positions, targets)
        self.positions = list(new)
        self.steps += 1
        for i, c in enumerate(new):
            self.trails[i].append(c)
        obs = {robot_name(i): self._observe(i) for i in range(self.n_robots)}
        truncated = self.steps >= self.preset.search.t_max
        self.done = truncated
        names = list(self.agents)
        if truncated:
            self.agents = []
        return (
            obs,
            {a: 0.0 for a in names},
            {a: False for a in names},
            {a: truncated for a in names},
            {a: {**self._info(), "blocked": blocked[i]} for i, a in enumerate(names)},
        )

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
        self._world = None

    def look_from(self, robot: int, cell: Cell) -> dict[str, Any]:
        """Put robot `robot` on `cell` and return its observation there: an *oracle* look.

        Not a move of the task (no step is counted, no path is walked, T_max does not
        apply): a diagnostic for experimenters, e.g. what the looks an episode left untaken
        could still have told its belief (``docs/scale/ceiling.py``). The observation is
        built as `step` builds one — occupancy detections, camera views of the objects not
        yet imaged from `cell` — and the camera memory is updated. `cell` must be a free cell
        of the world.
        """
        world = self.world
        if not 0 <= robot < self.n_robots:
            raise ConfigError(f"unknown robot {robot}; this team has {self.n_robots}")
        c = (int(cell[0]), int(cell[1]))
        w, h = world.scenario.shape
        if not (0 <= c[0] < w and 0 <= c[1] < h) or not world.floor_plan.is_free(c):
            raise ConfigError(f"look_from: {c} is not a free cell of the {w}x{h} world")
        self.positions[robot] = c
        return self._observe(robot)

    # -- what the agents are told and what evaluation may read ----------------------------------

    @property
    def world(self) -> World:
        if self._world is None:
            raise ConfigError("call reset() before using the environment")
        return self._world

    def task(self, robot: int = 0) -> Task:
        """Robot `robot`'s task statement: the world's, with that robot's start cell."""
        from dataclasses import replace

        return replace(self.world.task(), start=self.starts[robot])

    # -- internals ------------------------------------------------------------------------------

    def _info(self) -> dict[str, Any]:
        return {"steps": self.steps}

    def _declare(self, i: int, act: Declare) -> tuple[dict[str, Any], ...]:
        world = self.world
        self.done = True
        self.declared_by = i
        self.declared = None if act.cell is None else (int(act.cell[0]), int(act.cell[1]))
        correct = self.declared is not None and (
            world.candidate_id(self.declared) == world.scenario.target_id
        )
        names = list(self.agents)
        self.agents = []
        w, h = world.scenario.shape
        empty = {
            a: self._with_map(
                {
                    "position": np.asarray(self.positions[j], dtype=np.int64),
                    "detections": np.full((w, h), -1, dtype=np.int8),
                    "views": (),
                }
            )
            for j, a in enumerate(names)
        }
        reward = 1.0 if correct else -1.0
        return (
            empty,
            {a: reward for a in names},
            {a: True for a in names},
            {a: False for a in names},
            {a: {**self._info(), "correct": correct, "declared_by": i} for a in names},
        )

    def _observe(self, i: int) -> dict[str, Any]:
        """Robot i's observation, exactly as `SearchEnv` builds one (its own camera memory)."""
        obs, logs, objects, seen = observe_from(
            self.world, self.preset, self.positions[i], self._imaged_from[i]
        )
        self.target_seen |= seen
        self.last_views[i] = logs
        self.last_object_cells[i] = objects
        return self._with_map(obs)

    def _with_map(self, obs: dict[str, Any]) -> dict[str, Any]:
        """On a map, `obs` with the known floor plan (``free_map``, int8 [x, y], 1 = free)."""
        if self.preset.world.map is None:
            return obs
        if self._free_map is None:
            self._free_map = self.world.floor_plan.free.astype(np.int8)
        return {**obs, "free_map": self._free_map.copy()}  # fresh: a caller may keep it
