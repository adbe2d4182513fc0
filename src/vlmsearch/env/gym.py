"""Gymnasium adapter of `SearchEnv`, registered as ``vlmsearch/TargetSearch-v0``.

Needs the optional extra ``gym`` (``pip install 'vlmsearch[gym]'``). Spaces:

- action: ``Discrete(8 + W·H)`` — 0–7 the moves of `vlmsearch.env.MOVES`, ``8 + y·W + x``
  the declaration of the candidate at cell (x, y);
- observation: ``Dict(position=Box(int64, (2,)), detections=Box(int8, (W, H), -1..1),
  views=Sequence(Dict(cell=Box(int64, (2,)), image=Box(uint8, (S, S, 3)),
  seed=Box(int64, ()))))``.

``gymnasium.make("vlmsearch/TargetSearch-v0", preset="quick")`` after ``import
vlmsearch.env``, or ``gymnasium.make("vlmsearch.env:vlmsearch/TargetSearch-v0")``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from vlmsearch.config import Preset
from vlmsearch.env.core import SearchEnv
from vlmsearch.world.actions import MOVES

__all__ = ["ENV_ID", "TargetSearchEnv", "register_envs", "search_spaces"]

ENV_ID = "vlmsearch/TargetSearch-v0"


def search_spaces(preset: Preset) -> tuple[spaces.Dict, spaces.Discrete]:
    """One robot's (observation, action) spaces on a preset's grid (module docstring)."""
    w, h = preset.world.shape
    side = preset.world.image_size
    cell = spaces.Box(low=0, high=max(w, h) - 1, shape=(2,), dtype=np.int64)
    view = spaces.Dict(
        {
            "cell": cell,
            "image": spaces.Box(0, 255, shape=(side, side, 3), dtype=np.uint8),
            "seed": spaces.Box(0, 2**31 - 1, shape=(), dtype=np.int64),
        }
    )
    observation = spaces.Dict(
        {
            "position": cell,
            "detections": spaces.Box(-1, 1, shape=(w, h), dtype=np.int8),
            "views": spaces.Sequence(view),
        }
    )
    return observation, spaces.Discrete(len(MOVES) + w * h)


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
        self.core = SearchEnv(
            preset, render_mode=render_mode, description=description, vocabulary=vocabulary
        )
        self.render_mode = render_mode
        self.observation_space, self.action_space = search_spaces(self.core.preset)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None:
            # no seed given: draw one from Gymnasium's np_random so runs differ but repeat
            seed = int(self.np_random.integers(0, 2**31 - 1))
        return self.core.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        return self.core.step(action)

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        return self.core.render()

    def close(self) -> None:
        self.core.close()


def register_envs() -> None:
    """Register ``vlmsearch/TargetSearch-v0`` (and the team's ``vlmsearch/TeamSearch-v0``)
    with Gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="vlmsearch.env.gym:TargetSearchEnv")
    team_id = "vlmsearch/TeamSearch-v0"
    if team_id not in gymnasium.registry:
        gymnasium.register(id=team_id, entry_point="vlmsearch.env.team_gym:TeamTargetSearchEnv")
