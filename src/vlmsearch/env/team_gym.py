"""Gymnasium adapter of `TeamSearchEnv`, registered as ``vlmsearch/TeamSearch-v0``.

A joint (centralised) view of the team for single-agent Gymnasium code: the observation is
a ``Dict`` keyed by robot name of `TargetSearchEnv`'s per-robot observation space, the
action a ``Dict`` of per-robot ``Discrete(8 + W·H)`` (the same integer encoding), the
reward the team's (±1 at a declaration, 0 otherwise), and the episode ends for all at
once. The multi-agent API itself is `TeamSearchEnv` (a PettingZoo parallel environment).
``gymnasium.make("vlmsearch/TeamSearch-v0", preset="quick", robots=3)`` after ``import
vlmsearch.env``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
from gymnasium import spaces

from vlmsearch.config import Preset, get_preset
from vlmsearch.env.gym import TargetSearchEnv
from vlmsearch.env.team import TeamSearchEnv, robot_name

__all__ = ["TEAM_ENV_ID", "TeamTargetSearchEnv"]

TEAM_ENV_ID = "vlmsearch/TeamSearch-v0"


class TeamTargetSearchEnv(gymnasium.Env):  # type: ignore[misc]
    """`TeamSearchEnv` as one Gymnasium env with Dict spaces keyed by robot name."""

    metadata = {"render_modes": []}  # noqa: RUF012 (Gymnasium's convention)

    def __init__(self, preset: Preset | str = "quick", robots: int | None = None) -> None:
        p = get_preset(preset) if isinstance(preset, str) else preset
        if robots is not None:
            p = p.with_overrides(team={"robots": int(robots)})
        self.core = TeamSearchEnv(p)
        one = TargetSearchEnv(p)
        names = self.core.possible_agents
        self.observation_space = spaces.Dict({n: one.observation_space for n in names})
        self.action_space = spaces.Dict({n: one.action_space for n in names})

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        obs, infos = self.core.reset(seed=seed, options=options)
        return obs, {"robots": infos}

    def step(
        self, action: dict[str, Any]
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, rew, term, trunc, infos = self.core.step(action)
        first = robot_name(0)
        return obs, float(rew[first]), bool(term[first]), bool(trunc[first]), {"robots": infos}
