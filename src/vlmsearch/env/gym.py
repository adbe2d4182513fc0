"""Gymnasium adapter of `SearchEnv`, registered as ``vlmsearch/TargetSearch-v0``.

Needs the optional extra ``gym`` (``pip install 'vlmsearch[gym]'``). Spaces:

- action: ``Discrete(8 + W·H)`` — 0–7 the moves of `vlmsearch.env.MOVES`, ``8 + y·W + x``
  the declaration of the candidate at cell (x, y); a move the world does not allow (off
  the grid, into a wall, between two walls) leaves the robot where it is, the step counts,
  and ``info["blocked"]`` is True (every step's info has the key);
- observation: ``Dict(position=Box(int64, (2,)), detections=Box(int8, (W, H), -1..1),
  views=Sequence(Dict(cell=Box(int64, (2,)), image=Box(uint8, (S, S, 3)),
  seed=Box(int64, ()))))``, and on a map (``world.map``) ``free_map=MultiBinary((W, H))``:
  the known floor plan, int8 ``[x, y]``, 1 = free cell, 0 = wall (the same cells every
  step: the standard assumption of object search is a known map). (W, H) is the map's
  shape there. On the open grid there is no ``free_map`` key (the spaces of before).

``gymnasium.make("vlmsearch/TargetSearch-v0", preset="quick")`` after ``import
vlmsearch.env``, or ``gymnasium.make("vlmsearch.env:vlmsearch/TargetSearch-v0")``.

``vlmsearch/TargetSearch3D-v0`` (`TargetSearch3DEnv`, the ``3d`` extra too) is the same
task in the 3D world (``world.engine=miniworld``, vocabulary ``3d`` unless told): its
observation adds ``panorama=Box(uint8, (V, h, w, 3))``, the robot's first-person views of
this step (`engine3d.views` × `engine3d.frame_height` × `engine3d.frame_width`; after a
declaration, the last one again), and its views' images are crops of that panorama.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from vlmsearch.config import Preset
from vlmsearch.env.core import SearchEnv
from vlmsearch.world.actions import MOVES
from vlmsearch.world.layout import world_layout

__all__ = [
    "ENV_ID",
    "ENV_ID_3D",
    "TargetSearch3DEnv",
    "TargetSearchEnv",
    "free_map",
    "register_envs",
    "search_spaces",
]

ENV_ID = "vlmsearch/TargetSearch-v0"
ENV_ID_3D = "vlmsearch/TargetSearch3D-v0"


def search_spaces(preset: Preset) -> tuple[spaces.Dict, spaces.Discrete]:
    """One robot's (observation, action) spaces on a preset's grid (module docstring)."""
    w, h = world_layout(preset).plan.shape  # the map's shape on a map
    side = preset.world.image_size
    cell = spaces.Box(low=0, high=max(w, h) - 1, shape=(2,), dtype=np.int64)
    view = spaces.Dict(
        {
            "cell": cell,
            "image": spaces.Box(0, 255, shape=(side, side, 3), dtype=np.uint8),
            "seed": spaces.Box(0, 2**31 - 1, shape=(), dtype=np.int64),
        }
    )
    keys: dict[str, spaces.Space[Any]] = {
        "position": cell,
        "detections": spaces.Box(-1, 1, shape=(w, h), dtype=np.int8),
        "views": spaces.Sequence(view),
    }
    if preset.world.map is not None:
        keys["free_map"] = spaces.MultiBinary([w, h])
    return spaces.Dict(keys), spaces.Discrete(len(MOVES) + w * h)


def free_map(preset: Preset) -> np.ndarray | None:
    """The observation's ``free_map`` of `preset` (int8 (W, H), 1 = free; the start's region
    of the map, `world.layout`); None on the open grid."""
    if preset.world.map is None:
        return None
    return world_layout(preset).plan.free.astype(np.int8)


class TargetSearchEnv(gymnasium.Env):  # type: ignore[misc]
    """`SearchEnv` with Gymnasium spaces and seeding (``reset(seed=...)``)."""

    metadata = SearchEnv.metadata

    def __init__(
        self,
        preset: Preset | str = "quick",
        render_mode: str | None = None,
        description: str | None = None,
        vocabulary: str | None = None,
    ) -> None:
        self.core = SearchEnv(  # a move into a wall (or off the grid) is a no-op, as usual
            preset,
            render_mode=render_mode,
            description=description,
            vocabulary=vocabulary,
            blocked_moves="stay",
        )
        self.render_mode = render_mode
        self.observation_space, self.action_space = search_spaces(self.core.preset)
        self._free_map = free_map(self.core.preset)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None:
            # no seed given: draw one from Gymnasium's np_random so runs differ but repeat
            seed = int(self.np_random.integers(0, 2**31 - 1))
        obs, info = self.core.reset(seed=seed, options=options)
        return self._with_map(obs), info

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.core.step(action)
        return self._with_map(obs), reward, terminated, truncated, info

    def _with_map(self, obs: dict[str, Any]) -> dict[str, Any]:
        # a fresh copy each call: the caller may keep (or change) what it was given
        return obs if self._free_map is None else {**obs, "free_map": self._free_map.copy()}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        return self.core.render()

    def close(self) -> None:
        self.core.close()


class TargetSearch3DEnv(TargetSearchEnv):
    """`TargetSearchEnv` in the 3D world, with the panorama as an image observation (module
    doc). `preset` is taken with ``world.engine=miniworld``; `vocabulary` defaults to
    ``3d`` (the paper's shapes and patterns are not drawn in 3D)."""

    def __init__(
        self,
        preset: Preset | str = "quick",
        render_mode: str | None = None,
        description: str | None = None,
        vocabulary: str | None = "3d",
    ) -> None:
        from vlmsearch.config import get_preset

        base = get_preset(preset) if isinstance(preset, str) else preset
        super().__init__(
            base.with_overrides(world={"engine": "miniworld"}),
            render_mode=render_mode,
            description=description,
            vocabulary=vocabulary,
        )
        e = self.core.preset.engine3d
        self._pano_shape = (e.views, e.frame_height, e.frame_width, 3)
        base_space = self.observation_space
        assert isinstance(base_space, spaces.Dict)
        self.observation_space = spaces.Dict(
            {
                **base_space.spaces,
                "panorama": spaces.Box(0, 255, shape=self._pano_shape, dtype=np.uint8),
            }
        )
        self._pano = np.zeros(self._pano_shape, dtype=np.uint8)

    def _with_map(self, obs: dict[str, Any]) -> dict[str, Any]:
        frame = getattr(self.core.world, "frame", None)  # the last sensed (a Declare senses not)
        if frame is not None:
            self._pano = np.ascontiguousarray(frame.panorama.rgb)
        return {**super()._with_map(obs), "panorama": self._pano.copy()}


def register_envs() -> None:
    """Register ``vlmsearch/TargetSearch-v0``, ``vlmsearch/TargetSearch3D-v0`` (and the
    team's ``vlmsearch/TeamSearch-v0``) with Gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="vlmsearch.env.gym:TargetSearchEnv")
    if ENV_ID_3D not in gymnasium.registry:
        gymnasium.register(id=ENV_ID_3D, entry_point="vlmsearch.env.gym:TargetSearch3DEnv")
    team_id = "vlmsearch/TeamSearch-v0"
    if team_id not in gymnasium.registry:
        gymnasium.register(id=team_id, entry_point="vlmsearch.env.team_gym:TeamTargetSearchEnv")
