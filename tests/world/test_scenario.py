from __future__ import annotations

import hashlib
import itertools
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vlmsearch.config import WorldConfig, get_preset
from vlmsearch.errors import ConfigError, ScenarioError
from vlmsearch.world.render import BACKGROUND_RGB, DEFAULT_STYLE, hue_angle
from vlmsearch.world.scenario import generate_scenario, is_hard_distractor, style_rng
from vlmsearch.world.simulator import World


def _check_scenario(s, config: WorldConfig, all_hard: bool) -> None:  # type: ignore[no-untyped-def]
    assert len(s.candidates) == config.n_candidates
    cells = {c.cell for c in s.candidates}
    assert len(cells) == config.n_candidates, "candidates must sit on distinct cells"
    for c in s.candidates:
        assert 0 <= c.x < config.width and 0 <= c.y < config.height
    assert [c.id for c in s.candidates] == list(range(config.n_candidates))
    matching = [c for c in s.candidates if s.description.matches(c.attribute_dict())]
    assert [c.id for c in matching] == [s.target_id], "exactly one candidate matches"
    target = s.target.attribute_dict()
    if all_hard:
        for c in s.candidates:
            if c.id != s.target_id:
                assert is_hard_distractor(c.attribute_dict(), target, s.description)


def test_paper_hard_distractor_rule_many_seeds() -> None:
    config = WorldConfig()
    for seed in range(300):
        _check_scenario(generate_scenario(config, np.random.default_rng(seed)), config, True)


@given(
    seed=st.integers(0, 2**32 - 1),
    width=st.integers(1, 12),
    height=st.integers(1, 12),
    n=st.integers(1, 12),
    vocab=st.sampled_from(["paper", "default"]),
)
def test_hard_distractor_rule_property(
    seed: int, width: int, height: int, n: int, vocab: str
) -> None:
    if n > width * height:
        with pytest.raises(ScenarioError):
            generate_scenario(
                WorldConfig(width=width, height=height, n_candidates=n, vocabulary=vocab),
                np.random.default_rng(seed),
            )
        return
    config = WorldConfig(width=width, height=height, n_candidates=n, vocabulary=vocab)
    _check_scenario(generate_scenario(config, np.random.default_rng(seed)), config, True)


def test_partial_description_and_random_distractors() -> None:
    config = WorldConfig(description="striped triangle", hard_fraction=0.5, n_candidates=9)
    n_hard = 0
    for seed in range(50):
        s = generate_scenario(config, np.random.default_rng(seed))
        _check_scenario(s, config, all_hard=False)
        assert s.description.as_dict() == {"shape": "triangle", "pattern": "striped"}
        target = s.target.attribute_dict()
        n_hard += sum(
            is_hard_distractor(c.attribute_dict(), target, s.description)
            for c in s.candidates
            if c.id != s.target_id
        )
    # 4 of 8 distractors are drawn hard; random ones may be hard by chance.
    assert n_hard >= 50 * 4


def test_zero_hard_fraction_allows_single_attribute() -> None:
    config = WorldConfig(description="red", hard_fraction=0.0)
    s = generate_scenario(config, np.random.default_rng(0))
    _check_scenario(s, config, all_hard=False)


def test_impossible_requests_are_clear_errors() -> None:
    with pytest.raises(ScenarioError, match="do not fit"):
        generate_scenario(WorldConfig(width=3, height=3, n_candidates=10), np.random.default_rng(0))
    with pytest.raises(ScenarioError, match="no hard distractor"):
        generate_scenario(WorldConfig(description="red"), np.random.default_rng(0))
    with pytest.raises(ConfigError):
        WorldConfig(hard_fraction=1.5)


def test_determinism_same_seed_same_scenario() -> None:
    a = generate_scenario(WorldConfig(), np.random.default_rng(42))
    b = generate_scenario(WorldConfig(), np.random.default_rng(42))
    c = generate_scenario(WorldConfig(), np.random.default_rng(43))
    assert a == b
    assert a.to_json() == b.to_json()
    assert a != c


def test_json_schema() -> None:
    s = generate_scenario(WorldConfig(), np.random.default_rng(5))
    d = json.loads(s.to_json())
    assert {"width", "height", "description", "target_id", "candidates"} <= set(d)
    assert {"id", "x", "y", "attributes"} == set(d["candidates"][0])
    assert set(d["candidates"][0]["attributes"]) == {"color", "shape", "pattern"}


def test_occupancy_map() -> None:
    s = generate_scenario(WorldConfig(), np.random.default_rng(1))
    occ = s.occupancy()
    assert occ.shape == (20, 20) and occ.sum() == 10
    for c in s.candidates:
        assert occ[c.x, c.y]
        assert s.candidate_at(c.cell) == c


# -- persistent per-object appearance ---------------------------------------------------------

#: SHA-256 of every candidate's first two views and the scenario JSON of World(paper, 3), as
#: the world wrote them before styles existed: appearance_jitter 0 must keep them.
UNSTYLED_WORLD_DIGEST = "35ac99f35edb074547c5dd8b900e27fbc6c4f52e670f99386de9050d198a6aaa"


def _world_digest(world: World) -> str:
    h = hashlib.sha256()
    for c in world.scenario.candidates:
        for i in range(2):
            img, blur, seed = world.view(c.cell, i)
            h.update(img.tobytes())
            h.update(repr((blur, seed)).encode())
    h.update(world.scenario.to_json().encode())
    return h.hexdigest()


def test_jitter_zero_world_is_bit_identical_to_before_styles() -> None:
    world = World(get_preset("wide-view"), 3)
    assert all(c.style == DEFAULT_STYLE for c in world.scenario.candidates)
    assert all("style" not in c for c in world.scenario.to_dict()["candidates"])
    assert _world_digest(world) == UNSTYLED_WORLD_DIGEST


@pytest.mark.parametrize("seed", [0, 7, 31])
def test_styles_leave_the_scenario_draws_alone_and_differ_across_candidates(seed: int) -> None:
    plain = generate_scenario(WorldConfig(), np.random.default_rng(seed))
    styled = generate_scenario(WorldConfig(appearance_jitter=0.5), np.random.default_rng(seed))
    assert styled.target_id == plain.target_id and styled.description == plain.description
    for a, b in zip(plain.candidates, styled.candidates, strict=True):
        assert (a.id, a.cell, a.attributes) == (b.id, b.cell, b.attributes)
    styles = [c.style for c in styled.candidates]
    assert len(set(styles)) == len(styles)  # every candidate its own appearance
    assert all(abs(h) <= 0.5 * 6.0 and abs(s - 1.0) <= 0.5 * 0.05 for h, s in styles)
    again = generate_scenario(WorldConfig(appearance_jitter=0.5), np.random.default_rng(seed))
    assert again == styled
    assert [c["style"] for c in styled.to_dict()["candidates"]] == [list(s) for s in styles]


def test_style_stream_draws_nothing_from_the_scenario_generator() -> None:
    rng = np.random.default_rng(11)
    state = rng.bit_generator.state
    a = style_rng(rng, 3).random(2)
    assert rng.bit_generator.state == state
    np.testing.assert_array_equal(a, style_rng(np.random.default_rng(11), 3).random(2))
    assert not np.array_equal(a, style_rng(rng, 4).random(2))


def _hue_of(img: np.ndarray) -> float:
    diff = np.abs(img.astype(float) - np.asarray(BACKGROUND_RGB, float)).max(axis=2)
    return hue_angle(img[diff > 30].astype(float).mean(axis=0))


def test_a_candidate_keeps_its_style_in_every_view() -> None:
    preset = get_preset("paper").with_overrides(world={"appearance_jitter": 1.0})
    world = World(preset, 5)
    by_colour: dict[str, list[tuple[float, list[float]]]] = {}
    for c in world.scenario.candidates:
        hues = [_hue_of(world.view(c.cell, i)[0]) for i in range(6)]
        by_colour.setdefault(c.attribute_dict()["color"], []).append((c.style[0], hues))
    for entries in by_colour.values():
        for _, hues in entries:
            assert max(hues) - min(hues) < 1.0  # the same hue in every view (blur varies)
        # objects of one colour differ by their hue turns
        for (t1, h1), (t2, h2) in itertools.combinations(entries, 2):
            d = (np.mean(h1) - np.mean(h2) + 180) % 360 - 180
            assert d == pytest.approx(t1 - t2, abs=1.0)
