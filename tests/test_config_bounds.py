"""Preset fields have bounds that fit the machine, checked by the dataclasses themselves, so
the library raises the same one-line `ConfigError` as `--set` (issue 25, section 4)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from vlmsearch.config import (
    PRESETS,
    Preset,
    SearchConfig,
    SensorConfig,
    TeamConfig,
    VLMConfig,
    WorldConfig,
)
from vlmsearch.errors import ConfigError
from vlmsearch.planning.query_policy import budget_losses, make_query_policy

BAD: dict[str, tuple[Callable[[], Any], str]] = {
    "width 10^9": (lambda: WorldConfig(width=10**9), "world.width must be at most 1024"),
    "width 1e20 (a float, as JSON gives)": (lambda: WorldConfig(width=1e20), "world.width"),
    "height true": (lambda: WorldConfig(height=True), "world.height must be an integer"),
    "candidates 10^20": (
        lambda: WorldConfig(n_candidates_range=(2, 10**20)),
        "n_candidates_range HI must be at most 10000",
    ),
    "n_candidates 10^6": (lambda: WorldConfig(n_candidates=10**6), "at most 10000"),
    "radius 10^6": (lambda: SensorConfig(radius=10**6), "sensor.radius must be at most 16"),
    "t_max 10^26": (lambda: SearchConfig(t_max=10**26), "search.t_max must be at most 100000"),
    "t_max 1e26": (lambda: SearchConfig(t_max=1e26), "search.t_max must be an integer"),  # type: ignore[arg-type]
    "horizon 2.5": (lambda: SearchConfig(horizon=2.5), "search.horizon must be an integer"),  # type: ignore[arg-type]
    "image_size 32.5": (lambda: WorldConfig(image_size=32.5), "world.image_size must be an"),  # type: ignore[arg-type]
    "image_radius 0.5": (lambda: SensorConfig(image_radius=0.5), "sensor.image_radius must be"),  # type: ignore[arg-type]
    "start (1.5, 2)": (lambda: WorldConfig(start=(1.5, 2)), "world.start x must be an integer"),  # type: ignore[arg-type]
    "robots 10^6": (lambda: TeamConfig(robots=10**6), "team.robots must be at most 64"),
    "overconfidence inf": (lambda: VLMConfig(overconfidence=math.inf), "finite"),
    "lapse_exponent nan": (lambda: VLMConfig(lapse_exponent=math.nan), "finite"),
    "count prior 1e308": (
        lambda: SearchConfig(candidate_count="unknown", count_prior="poisson:1e308"),
        "at most 10000",
    ),
    "assumed 10^9": (lambda: SearchConfig(candidate_count="assumed:1000000000"), "at most"),
    "horizon 7 radius 4": (
        lambda: Preset(name="x", search=SearchConfig(horizon=7), sensor=SensorConfig(radius=4)),
        "lower the horizon or radius",
    ),
    "trials 0": (lambda: Preset(name="x", trials=0), "trials must be >= 1"),
    "budget k 1e30": (lambda: make_query_policy("budget:k=1e30"), "k must be at most 10000"),
    "from_dict width 1e20": (
        lambda: Preset.from_dict({"name": "x", "world": {"width": 1e20}}),
        "world.width",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_out_of_bounds_is_a_config_error_naming_the_bound(case: str) -> None:
    build, phrase = BAD[case]
    with pytest.raises(ConfigError, match=phrase.replace("(", r"\(")) as info:
        build()
    assert "\n" not in str(info.value)


def test_every_preset_and_the_bounds_themselves_are_valid() -> None:
    for preset in PRESETS.values():
        assert Preset.from_dict(preset.to_dict()) == preset
    WorldConfig(width=1024, height=1024, n_candidates=10_000)
    SensorConfig(radius=16)
    SearchConfig(t_max=100_000, horizon=7)
    Preset(name="x", search=SearchConfig(horizon=5), sensor=SensorConfig(radius=16))
    TeamConfig(robots=64)
    make_query_policy("budget:k=10000")


def test_budget_losses_do_not_grow_with_k() -> None:
    rng = np.random.default_rng(0)
    v, q = rng.random((9, 5, 5)), rng.random((9, 5, 5))
    exact = budget_losses(v, q, 9)
    # a cap of at least F looks drops nothing; the table stays F rows however large k is
    # (k = 10^9 rows of 25 floats would need 186 GiB)
    assert np.array_equal(budget_losses(v, q, 10**9), exact)
    assert np.array_equal(budget_losses(v, q, 12), exact)
    assert np.allclose(exact, 0.0, atol=1e-12)
    assert budget_losses(v, q, 2).any()
