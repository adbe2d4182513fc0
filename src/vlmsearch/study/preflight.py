"""Every setting a study will run, checked before the study writes its first file.

Some settings can only be checked against a world: a count prior that cannot hold the
grid's N, a prior that overflows, a vocabulary the observation model does not know. An
episode finds them when it starts, which in a study is after `config.json` and the lock
exist, so a corrected rerun used to be refused as "a different study". `check_runs`
starts every setting's episode once (`episode.check_episode`: world and agent, no VLM,
no step) before anything is written; it raises what that episode would (`ConfigError`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from vlmsearch.config import Preset
from vlmsearch.planning.base import make_planner
from vlmsearch.study.conditions import Condition

__all__ = ["check_runs"]


def check_runs(
    presets: Iterable[Preset],
    conditions: Sequence[Condition],
    *,
    seed: int = 0,
    interface: str | None = None,
    observation_model: dict[str, Any] | None = None,
) -> None:
    """Start each preset's first episode with the first condition; build every planner.

    One world per preset (a few milliseconds each) and one planner per condition: the
    planner does not depend on the world, the world not on the planner.
    """
    from vlmsearch.episode import check_episode
    from vlmsearch.study.trial import observation_model as parse_model

    model = parse_model(observation_model)
    for cond in conditions:
        make_planner(cond.planner, **cond.params_dict())
    if not conditions:
        return
    first = conditions[0]
    for preset in presets:
        check_episode(
            preset,
            first.planner,
            first.params_dict(),
            seed,
            interface=interface,
            observation_model=model,
        )
