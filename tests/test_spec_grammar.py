"""One spec grammar, ``name:key=value:key=value``, for every spec a preset holds (issue 26).

Planners, stop rules, query policies, interfaces and conditions were already parsed by
`registry.parse_spec`; the candidate count, the count prior and the team's sharing now are
too (`config.parse_config_spec`), with their older shorthands (``assumed:12``,
``uniform:1,8``, ``poisson:10``, ``periodic:5``) kept as aliases of the keyed forms. The
text is stored as written, so files (config.json, trials.csv) keep their values.
"""

from __future__ import annotations

import pytest

from vlmsearch.config import (
    MAX_STEPS,
    SearchConfig,
    TeamConfig,
    parse_candidate_count,
    parse_config_spec,
    parse_count_prior,
)
from vlmsearch.errors import ConfigError

SAME = [
    (parse_candidate_count, "assumed:12", "assumed:k=12", ("assumed", 12)),
    (parse_candidate_count, "known", " known ", ("known", None)),
    (parse_count_prior, "uniform:1,8", "uniform:lo=1:hi=8", ("uniform", 1.0, 8.0)),
    (parse_count_prior, "uniform:1:8", "uniform:hi=8:lo=1", ("uniform", 1.0, 8.0)),
    (parse_count_prior, "poisson:10", "poisson:mean=10", ("poisson", 10.0, 0.0)),
    (parse_count_prior, "poisson:2.5", "poisson:mean=2.5", ("poisson", 2.5, 0.0)),
]


@pytest.mark.parametrize(("parse", "short", "keyed", "value"), SAME)
def test_a_shorthand_and_its_keyed_form_parse_the_same(
    parse: object, short: str, keyed: str, value: tuple
) -> None:
    assert parse(short) == parse(keyed) == value  # type: ignore[operator]


def test_keys_are_read_by_name_not_by_position() -> None:
    # the parser before the one grammar dropped the keys: this read as LO = 8, HI = 1
    assert parse_count_prior("uniform:hi=8:lo=1") == ("uniform", 1.0, 8.0)


def test_sharing_period_in_both_forms() -> None:
    assert TeamConfig(sharing="periodic:5").sharing_period == 5
    assert TeamConfig(sharing="periodic:every=5").sharing_period == 5
    assert TeamConfig(sharing="full").sharing_period == 1
    assert TeamConfig(sharing="none").sharing_period is None
    with pytest.raises(ConfigError, match="at most"):
        TeamConfig(sharing=f"periodic:{MAX_STEPS + 1}")  # longer than any episode


def test_the_text_is_kept_as_written() -> None:
    # normalising would rewrite config.json and the count/team studies' trials.csv values
    cfg = SearchConfig(candidate_count="assumed:12", count_prior="uniform:1,12")
    assert (cfg.candidate_count, cfg.count_prior) == ("assumed:12", "uniform:1,12")
    assert TeamConfig(robots=2, sharing="periodic:5").sharing == "periodic:5"


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: parse_candidate_count("assumed"), "use known, unknown or assumed:k=K"),
        (lambda: parse_candidate_count("assumed:k=3:k=4"), "repeated key"),
        (lambda: parse_candidate_count("assumed:n=3"), "use known, unknown or assumed:k=K"),
        (lambda: parse_candidate_count("known:3"), "known"),
        (lambda: parse_candidate_count("assumed:2.5"), "needs an integer"),
        (lambda: parse_count_prior("uniform:a=1:b=5"), "uniform:lo=LO:hi=HI"),
        (lambda: parse_count_prior("uniform:5,1"), "LO <= HI"),
        (lambda: parse_count_prior("poisson:nan"), "not a finite number"),
        (lambda: parse_count_prior("poisson:x"), "the mean must be a number > 0"),
        (lambda: parse_count_prior("gamma:2"), "use uniform"),
        (lambda: TeamConfig(sharing="periodic:every=0"), "team.sharing"),
        (lambda: TeamConfig(sharing="periodic"), "periodic:every=M"),
    ],
)
def test_mistakes_are_one_line_config_errors(call: object, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        call()  # type: ignore[operator]
    assert words in str(info.value) and "\n" not in str(info.value)


def test_parse_config_spec_gives_the_name_and_typed_values() -> None:
    name, params = parse_config_spec("budget:k=3", "x", {"budget": ("k",)}, "budget:k=K")
    assert (name, params) == ("budget", {"k": 3})
