"""Free-form descriptions: the weighted model, the embedded parser, its bad-input errors,
and scenario generation from a description (target drawn from it, distractors against it)."""

from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.config import WorldConfig
from vlmsearch.errors import DescriptionError, ScenarioError
from vlmsearch.world.attributes import (
    DEFAULT_VOCABULARY,
    PAPER_VOCABULARY,
    Description,
    parse_description,
)
from vlmsearch.world.parser import HEDGE_WEIGHT, edit_distance, parse
from vlmsearch.world.scenario import generate_scenario, is_hard_distractor

D = DEFAULT_VOCABULARY


def weights(text: str, vocab=D) -> dict[str, dict[str, float]]:  # type: ignore[no-untyped-def]
    return parse(text, vocab).description.weights()


# -- the model ------------------------------------------------------------------------------


def test_one_value_weights_are_the_crisp_description() -> None:
    crisp = Description.from_mapping({"color": "red", "shape": "triangle"}, D)
    same = Description.from_mapping({"color": {"red": 1.0}, "shape": {"triangle": 0.5}}, D)
    assert same == crisp and crisp.is_crisp
    assert crisp.targets(D) == (0, 0)
    assert crisp.as_dict() == {"color": "red", "shape": "triangle"}


def test_weighted_description_model() -> None:
    d = Description.from_mapping({"color": {"red": 0.5, "orange": 1.0, "blue": 0.0}}, D)
    assert not d.is_crisp
    assert d.weights() == {"color": {"red": 0.5, "orange": 1.0}}  # zeros dropped, max 1
    assert d.targets(D) == ((0.5, 0.0, 0.0, 0.0, 0.0, 1.0),)
    assert d.matches({"color": "red", "shape": "star"}) and not d.matches({"color": "blue"})
    assert d.weight("shape", "star") == 1.0  # a free attribute accepts everything
    with pytest.raises(DescriptionError, match="weighted"):
        d.as_dict()
    with pytest.raises(DescriptionError, match="every weight is 0"):
        Description.from_mapping({"color": {"red": 0.0}}, D)
    with pytest.raises(DescriptionError, match=r"in \[0, 1\]"):
        Description.from_mapping({"color": {"red": 1.5}}, D)
    with pytest.raises(DescriptionError):
        Description.from_mapping({"color": {"teal": 1.0}}, D)


# -- the parser -----------------------------------------------------------------------------


def test_the_issue_examples() -> None:
    assert parse_description("the crimson stripy three-sided thing", D).as_dict() == {
        "color": "red",
        "shape": "triangle",
        "pattern": "striped",
    }
    assert weights("a red triangle that is not striped")["pattern"] == {
        "solid": 1.0,
        "checkerboard": 1.0,
        "dotted": 1.0,
    }
    assert weights("red or orange, with dots") == {
        "color": {"red": 1.0, "orange": 1.0},
        "pattern": {"dotted": 1.0},
    }
    assert weights("reddish")["color"] == {
        "red": 1.0,
        "purple": HEDGE_WEIGHT,
        "orange": HEDGE_WEIGHT,
    }


@pytest.mark.parametrize(
    ("text", "same_as"),
    [
        ("scarlet triangle", "red triangle"),
        ("with stripes", "striped"),
        ("stripy", "striped"),
        ("chequered", "checkerboard"),
        ("checkered", "checkerboard"),
        ("polka-dot", "dotted"),
        ("spotted", "dotted"),
        ("please find the blue one", "blue"),
        ("triangle striped red", "red striped triangle"),
        ("trinagle", "triangle"),  # a transposition: one edit
        ("bleu", "blue"),
    ],
)
def test_synonyms_order_filler_and_typos(text: str, same_as: str) -> None:
    assert parse_description(text, D) == parse_description(same_as, D)


def test_typo_readings_are_reported() -> None:
    got = parse("crimsn triangle", D)
    assert got.warnings == ("read 'crimsn' as 'crimson'",)
    assert parse(got.kept, D).description == got.description and not parse(got.kept, D).warnings


def test_negation_and_disjunction_combine() -> None:
    assert weights("neither red nor blue")["color"] == {
        v: 1.0 for v in ("green", "yellow", "purple", "orange")
    }
    assert weights("red or blue, but not blue") == {"color": {"red": 1.0}}
    assert weights("anything but a star")["shape"] == {
        v: 1.0 for v in D["shape"].values if v != "star"
    }
    # a value outside the vocabulary excludes nothing when negated
    assert weights("not orange triangle", PAPER_VOCABULARY) == {"shape": {"triangle": 1.0}}


def test_edit_distance() -> None:
    assert edit_distance("red", "red") == 0
    assert edit_distance("rde", "red") == 1  # transposition
    assert edit_distance("tringle", "triangle") == 1
    assert edit_distance("kitten", "sitting") == 3


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("please find the thing", "names no attribute"),
        ("", "names no attribute"),
        ("red and blue", "contradictory"),
        ("a striped solid square", "contradictory"),
        ("not red, not blue, not green", "contradictory"),
        ("orange triangle", "outside vocabulary 'paper'"),  # a required slot
        ("red wobbly triangle", "unknown word 'wobbly'"),
        ("red or triangle", "different attributes"),
        ("red or", "'or' without a value after it"),
        ("a triangle that is not", "negation without a value"),
    ],
)
def test_bad_descriptions(text: str, fragment: str) -> None:
    with pytest.raises(DescriptionError) as err:
        parse(text, PAPER_VOCABULARY)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_word_names_the_nearest_known_words_and_lenient_drops_it() -> None:
    with pytest.raises(DescriptionError, match="nearest known words: 'circle'"):
        parse("red sircel", PAPER_VOCABULARY)  # two edits from circle: not read as it
    got = parse("red wobbly triangle", PAPER_VOCABULARY, lenient=True)
    assert got.description.as_dict() == {"color": "red", "shape": "triangle"}
    assert len(got.warnings) == 1 and "dropped unknown word 'wobbly'" in got.warnings[0]
    assert got.kept == "red triangle"


# -- scenarios ------------------------------------------------------------------------------


def test_a_paraphrase_gives_the_same_scenario_as_the_exact_words() -> None:
    exact = generate_scenario(
        WorldConfig(description="red striped triangle"), np.random.default_rng(3)
    )
    free = generate_scenario(
        WorldConfig(description="the crimson stripy three-sided thing"),
        np.random.default_rng(3),
    )
    assert free == exact
    assert free.target.attribute_dict() == {
        "color": "red",
        "shape": "triangle",
        "pattern": "striped",
    }


@pytest.mark.parametrize(
    "text",
    ["a red or green triangle that is not striped", "reddish star, not dotted", "not blue, round"],
)
def test_target_from_description_and_distractors_against_it(text: str) -> None:
    vocab = "default"
    desc = parse_description(text, D)
    for seed in range(12):
        scen = generate_scenario(
            WorldConfig(vocabulary=vocab, description=text, hard_fraction=1.0),
            np.random.default_rng(seed),
        )
        target = scen.target.attribute_dict()
        assert desc.matches(target)
        for c in scen.candidates:
            if c.id != scen.target_id:
                assert not desc.matches(c.attribute_dict())
                assert is_hard_distractor(c.attribute_dict(), target, desc)


def test_hedged_target_is_drawn_in_proportion_to_the_weights() -> None:
    colours = [
        generate_scenario(
            WorldConfig(vocabulary="default", description="reddish star", hard_fraction=0.0),
            np.random.default_rng(s),
        ).target.attribute_dict()["color"]
        for s in range(600)
    ]
    share = colours.count("red") / len(colours)
    assert set(colours) == {"red", "orange", "purple"}
    assert share == pytest.approx(1.0 / (1.0 + 2 * HEDGE_WEIGHT), abs=0.06)


def test_one_attribute_description_has_no_hard_distractor() -> None:
    with pytest.raises(ScenarioError, match="no hard distractor"):
        generate_scenario(WorldConfig(description="not blue"), np.random.default_rng(0))


def test_json_weights_are_a_description_too() -> None:
    got = parse('{"color": {"red": 1, "orange": 0.25}, "shape": {"star": 1}}', D)
    assert got.parser == "weights"
    assert got.description.weights() == {
        "color": {"red": 1.0, "orange": 0.25},
        "shape": {"star": 1.0},
    }
    whole = parse("reddish star", D).to_json()  # a whole `parse --json` answer reads back
    assert parse(whole, D).description == parse("reddish star", D).description
    for bad, fragment in [
        ("{bad", "not JSON"),
        ('{"color": [1]}', "JSON weights must look like"),
        ('{"color": {"teal": 1}}', "'teal' is not a color"),
        ('{"size": {"big": 1}}', "unknown attribute 'size'"),
        ('{"color": {"red": 0}}', "every weight is 0"),
    ]:
        with pytest.raises(DescriptionError, match=fragment):
            parse(bad, D)


def test_weighted_scenarios_are_deterministic() -> None:
    cfg = WorldConfig(vocabulary="default", description="a reddish star that is not dotted")
    a = generate_scenario(cfg, np.random.default_rng(11))
    b = generate_scenario(cfg, np.random.default_rng(11))
    assert a == b and a.to_json() == b.to_json()


def test_embedded_parser_object_is_the_function() -> None:
    from vlmsearch.world.parser import EmbeddedParser

    p = EmbeddedParser(lenient=True)
    assert p.name == "embedded"
    assert p.parse("red wobbly star", D).description == parse("red star", D).description
