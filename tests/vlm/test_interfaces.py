"""Elicitation interfaces: exact parsing of hand-written answers, typed errors, requests."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from vlmsearch.errors import VlmsearchError
from vlmsearch.registry import Registry
from vlmsearch.vlm import (
    INTERFACES,
    TOKEN_LOGPROB_EPS,
    AllZeroError,
    AttributeQuery,
    Capabilities,
    CapabilityError,
    Choice,
    InvalidScoreError,
    MalformedAnswerError,
    NotJSONError,
    ProbabilitySumError,
    RefusalError,
    SchemaError,
    TokenLogprob,
    TruncatedError,
    UnknownInterfaceError,
    UnknownValueError,
    VLMResponse,
    get_interface,
    interface_names,
)

COLOR3 = AttributeQuery("color", ("red", "blue", "green"))
SHAPE3 = AttributeQuery("shape", ("triangle", "circle", "square"))
COLOR6 = AttributeQuery("color", ("red", "blue", "green", "yellow", "purple", "orange"))
IMG = np.full((64, 64, 3), 128, np.uint8)


def resp(*texts: str, finish: str = "stop") -> VLMResponse:
    return VLMResponse(tuple(Choice(t, finish_reason=finish) for t in texts), model="m")


def letter(token: str, top: list[tuple[str, float]], text: str | None = None) -> VLMResponse:
    lp = dict(top).get(token, -1.0)
    choice = Choice(token if text is None else text, (TokenLogprob(token, lp, tuple(top)),))
    return VLMResponse((choice,), model="m")


def parse(name: str, responses: list[VLMResponse], attrs: list[AttributeQuery]) -> dict:
    return get_interface(name).parse(responses, attrs)


# -- registry -------------------------------------------------------------------------------


def test_registry_has_the_six_interfaces() -> None:
    assert isinstance(INTERFACES, Registry) and INTERFACES.group == "vlmsearch.interfaces"
    assert interface_names() == (  # the paper's order, which studies and tables keep
        "direct-score",
        "direct-probability",
        "token-logprob",
        "sampling",
        "verbal-top1",
        "verbal-topk",
    )
    assert set(INTERFACES) == set(interface_names())
    for name in INTERFACES:
        assert get_interface(name).name == name
        assert INTERFACES.origin(name) == "vlmsearch"


def test_interface_specs() -> None:
    assert get_interface("sampling:n=5:temperature=0.5") == get_interface(
        "sampling", n=5, temperature=0.5
    )
    assert get_interface("verbal-topk:k=2").k == 2
    with pytest.raises(VlmsearchError, match="no parameter"):
        get_interface("direct-score:n=3")
    with pytest.raises(VlmsearchError, match="integer"):
        get_interface("sampling:n=many")
    with pytest.raises(UnknownInterfaceError):
        get_interface("nope:n=3")


def test_unknown_interface_lists_names() -> None:
    with pytest.raises(UnknownInterfaceError, match="direct-score") as e:
        get_interface("direct-scores")
    assert isinstance(e.value, VlmsearchError)


def test_interface_parameters() -> None:
    assert get_interface("sampling", n=5, temperature=0.5).n == 5
    assert get_interface("verbal-topk", k=2).k == 2
    with pytest.raises(VlmsearchError):
        get_interface("sampling", n=0)
    with pytest.raises(VlmsearchError):
        get_interface("direct-score", n=3)


# -- hand-written answers, expected distributions written out --------------------------------


def test_direct_score_normalizes_scores() -> None:
    ans = json.dumps(
        {
            "color": {"red": 8, "blue": 2, "green": 0},
            "shape": {"triangle": 1, "circle": 1, "square": 2},
        }
    )
    d = parse("direct-score", [resp(ans)], [COLOR3, SHAPE3])
    np.testing.assert_allclose(d["color"], [0.8, 0.2, 0.0])
    np.testing.assert_allclose(d["shape"], [0.25, 0.25, 0.5])


def test_direct_score_is_lenient_on_case_fences_and_prose() -> None:
    ans = 'Sure! Here it is:\n```json\n{"Color": {"RED": 3, " blue ": 1, "green": 0}}\n```'
    np.testing.assert_allclose(
        parse("direct-score", [resp(ans)], [COLOR3])["color"], [0.75, 0.25, 0]
    )
    fenced = '```json\n{"color": {"red": 1, "blue": 1, "green": 2}}\n```'
    np.testing.assert_allclose(
        parse("direct-score", [resp(fenced)], [COLOR3])["color"], [0.25, 0.25, 0.5]
    )


def test_direct_probability_renormalizes() -> None:
    ans = '{"color": {"red": 0.5, "blue": 0.3, "green": 0.1}}'  # sums to 0.9
    d = parse("direct-probability", [resp(ans)], [COLOR3])
    np.testing.assert_allclose(d["color"], [0.5 / 0.9, 0.3 / 0.9, 0.1 / 0.9])


def test_token_logprob_softmax_over_labels_with_floor() -> None:
    top = [("A", math.log(0.6)), ("B", math.log(0.3)), ("The", math.log(0.05))]
    d = parse("token-logprob", [letter("A", top)], [COLOR3])
    expected = np.array([0.6, 0.3, TOKEN_LOGPROB_EPS])
    np.testing.assert_allclose(d["color"], expected / expected.sum())


def test_token_logprob_merges_label_variants() -> None:
    top = [("A", math.log(0.5)), (" A", math.log(0.2)), ("B.", math.log(0.1)), ("a", math.log(0.1))]
    d = parse("token-logprob", [letter("A", top)], [COLOR3])
    expected = np.array([0.7, 0.1, TOKEN_LOGPROB_EPS])  # "a" is the article, not label A
    np.testing.assert_allclose(d["color"], expected / expected.sum())


def test_token_logprob_one_response_per_attribute() -> None:
    r1 = letter("B", [("B", math.log(0.9)), ("A", math.log(0.1))])
    r2 = letter("C", [("C", math.log(0.5)), ("B", math.log(0.5))])
    d = parse("token-logprob", [r1, r2], [COLOR3, SHAPE3])
    e1 = np.array([0.1, 0.9, TOKEN_LOGPROB_EPS])
    e2 = np.array([TOKEN_LOGPROB_EPS, 0.5, 0.5])
    np.testing.assert_allclose(d["color"], e1 / e1.sum())
    np.testing.assert_allclose(d["shape"], e2 / e2.sum())


def test_token_logprob_ignores_length_finish() -> None:
    choice = Choice("A", (TokenLogprob("A", 0.0, (("A", 0.0),)),), finish_reason="length")
    d = parse("token-logprob", [VLMResponse((choice,), "m")], [COLOR3])
    assert d["color"].argmax() == 0


def test_sampling_counts_with_half_pseudocounts() -> None:
    texts = ['{"color": "red"}', '{"color": "red"}', '{"color": "blue"}', '{"color": "Red"}']
    d = parse("sampling", [resp(*texts)], [COLOR3])
    np.testing.assert_allclose(d["color"], [3.5 / 5.5, 1.5 / 5.5, 0.5 / 5.5])


def test_sampling_counts_across_single_sample_responses() -> None:
    rs = [resp('{"color": "green", "shape": "circle"}') for _ in range(3)]
    rs.append(resp('{"color": "blue", "shape": "circle"}'))
    d = parse("sampling", rs, [COLOR3, SHAPE3])
    np.testing.assert_allclose(d["color"], [0.5 / 5.5, 1.5 / 5.5, 3.5 / 5.5])
    np.testing.assert_allclose(d["shape"], [0.5 / 5.5, 4.5 / 5.5, 0.5 / 5.5])


def test_sampling_drops_a_minority_of_bad_samples() -> None:
    texts = ['{"color": "red"}', '{"color": "pink"}', '{"color": "red"}']
    d = parse("sampling", [resp(*texts)], [COLOR3])  # n = 2 valid samples
    np.testing.assert_allclose(d["color"], [2.5 / 3.5, 0.5 / 3.5, 0.5 / 3.5])
    with pytest.raises(UnknownValueError):
        parse("sampling", [resp('{"color": "pink"}', "no", '{"color": "red"}')], [COLOR3])


def test_verbal_top1_spreads_the_rest() -> None:
    d = parse("verbal-top1", [resp('{"color": {"answer": "blue", "confidence": 0.7}}')], [COLOR3])
    np.testing.assert_allclose(d["color"], [0.15, 0.7, 0.15])
    d = parse("verbal-top1", [resp('{"color": {"answer": "red", "confidence": 80}}')], [COLOR3])
    np.testing.assert_allclose(d["color"], [0.8, 0.1, 0.1])  # percent read as 0.8


def test_verbal_topk_leftover_and_renormalization() -> None:
    ans = (
        '{"color": [{"value": "red", "probability": 0.5}, {"value": "orange", "probability": 0.3}]}'
    )
    d = parse("verbal-topk", [resp(ans)], [COLOR6])
    np.testing.assert_allclose(d["color"], [0.5, 0.05, 0.05, 0.05, 0.05, 0.3])
    over = (
        '{"color": [{"value": "red", "probability": 0.8}, {"value": "orange", "probability": 0.4}]}'
    )
    d = parse("verbal-topk", [resp(over)], [COLOR6])
    np.testing.assert_allclose(d["color"], [0.8 / 1.2, 0, 0, 0, 0, 0.4 / 1.2])
    every = (
        '{"color": [{"value": "green", "probability": 0.5}, {"value": "red", "probability": 0.3},'
        ' {"value": "blue", "probability": 0.1}]}'
    )
    d = parse("verbal-topk", [resp(every)], [COLOR3])  # all K listed, sum 0.9: renormalize
    np.testing.assert_allclose(d["color"], [0.3 / 0.9, 0.1 / 0.9, 0.5 / 0.9])


# -- malformed answers: one typed error each, raw kept ---------------------------------------

MALFORMED: list[tuple[str, str, type[MalformedAnswerError], str]] = [
    ("direct-score", "red is the most likely colour", NotJSONError, "stop"),
    ("direct-score", "{'color': {'red': 5}}", NotJSONError, "stop"),
    ("direct-score", '["red", 5]', SchemaError, "stop"),
    ("direct-score", '{"shape": {"triangle": 1}}', SchemaError, "stop"),
    ("direct-score", '{"color": [8, 1, 1]}', SchemaError, "stop"),
    ("direct-score", '{"color": {"red": 8, "blue": 1}}', SchemaError, "stop"),
    ("direct-score", '{"color": {"red": "8", "blue": 1, "green": 1}}', SchemaError, "stop"),
    ("direct-score", '{"color": {"red": true, "blue": 1, "green": 1}}', SchemaError, "stop"),
    ("direct-score", '{"color": {"red": 1, "Red": 2, "blue": 1, "green": 1}}', SchemaError, "stop"),
    ("direct-score", '{"color": {"red": 8, "pink": 1, "green": 1}}', UnknownValueError, "stop"),
    ("direct-score", '{"color": {"red": -1, "blue": 1, "green": 1}}', InvalidScoreError, "stop"),
    ("direct-score", '{"color": {"red": NaN, "blue": 1, "green": 1}}', InvalidScoreError, "stop"),
    (
        "direct-score",
        '{"color": {"red": Infinity, "blue": 1, "green": 1}}',
        InvalidScoreError,
        "stop",
    ),
    ("direct-score", '{"color": {"red": 0, "blue": 0, "green": 0}}', AllZeroError, "stop"),
    ("direct-score", '{"color": {"red": 8, "bl', TruncatedError, "stop"),
    ("direct-score", '{"color": {"red": 8, "blue": 1', TruncatedError, "stop"),
    ("direct-score", '{"color": {"red": 8, "blue": 1, "green": 1}}}', NotJSONError, "stop"),
    ("direct-score", '{"color": {"red": 8, "blue": 1, "green": 1}}', TruncatedError, "length"),
    ("direct-score", '{"color": {"red": 8, "blue": 1, "green": 1}}', RefusalError, "refusal"),
    ("direct-score", "I'm sorry, but I can't help with identifying that.", RefusalError, "stop"),
    ("direct-score", "", RefusalError, "stop"),
    ("direct-score", "   ", RefusalError, "stop"),
    ("direct-score", '{"refusal": "I cannot answer this."}', RefusalError, "stop"),
    ("direct-score", "", RefusalError, "content_filter"),
    (
        "direct-probability",
        '{"color": {"red": 1.5, "blue": 0, "green": 0}}',
        InvalidScoreError,
        "stop",
    ),
    (
        "direct-probability",
        '{"color": {"red": 0.1, "blue": 0.1, "green": 0.1}}',
        ProbabilitySumError,
        "stop",
    ),
    (
        "direct-probability",
        '{"color": {"red": 0.9, "blue": 0.9, "green": 0.2}}',
        ProbabilitySumError,
        "stop",
    ),
    ("direct-probability", '{"color": {"red": 0, "blue": 0, "green": 0}}', AllZeroError, "stop"),
    (
        "direct-probability",
        '{"color": {"red": 70, "blue": 20, "green": 10}}',
        InvalidScoreError,
        "stop",
    ),
    ("sampling", '{"color": "pink"}', UnknownValueError, "stop"),
    ("sampling", '{"color": 3}', SchemaError, "stop"),
    ("sampling", '{"colour": "red"}', SchemaError, "stop"),
    ("sampling", "red", NotJSONError, "stop"),
    ("verbal-top1", '{"color": {"answer": "red"}}', SchemaError, "stop"),
    ("verbal-top1", '{"color": "red"}', SchemaError, "stop"),
    ("verbal-top1", '{"color": {"answer": "pink", "confidence": 0.9}}', UnknownValueError, "stop"),
    ("verbal-top1", '{"color": {"answer": "red", "confidence": 150}}', InvalidScoreError, "stop"),
    ("verbal-top1", '{"color": {"answer": "red", "confidence": -0.2}}', InvalidScoreError, "stop"),
    ("verbal-top1", '{"color": {"answer": "red", "confidence": "high"}}', SchemaError, "stop"),
    ("verbal-topk", '{"color": []}', SchemaError, "stop"),
    ("verbal-topk", '{"color": {"red": 0.9}}', SchemaError, "stop"),
    (
        "verbal-topk",
        '{"color": [{"value": "red", "probability": 0.5}, {"value": "red", "probability": 0.2}]}',
        SchemaError,
        "stop",
    ),
    (
        "verbal-topk",
        '{"color": [{"value": "pink", "probability": 0.5}]}',
        UnknownValueError,
        "stop",
    ),
    ("verbal-topk", '{"color": [{"value": "red", "probability": NaN}]}', InvalidScoreError, "stop"),
    ("verbal-topk", '{"color": [{"value": "red", "probability": 500}]}', InvalidScoreError, "stop"),
    ("verbal-topk", '{"color": [{"value": "red"}]}', SchemaError, "stop"),
    (
        "verbal-topk",
        '{"color": [{"value": "red", "probability": 0}, {"value": "blue", "probability": 0},'
        ' {"value": "green", "probability": 0}]}',
        AllZeroError,
        "stop",
    ),
]


@pytest.mark.parametrize(("name", "text", "error", "finish"), MALFORMED)
def test_malformed_answer_raises_its_typed_error(
    name: str, text: str, error: type[MalformedAnswerError], finish: str
) -> None:
    with pytest.raises(error) as e:
        parse(name, [resp(text, finish=finish)], [COLOR3])
    assert e.value.raw == text
    assert isinstance(e.value, MalformedAnswerError)
    assert isinstance(e.value, VlmsearchError) and isinstance(e.value, ValueError)
    assert "\n" not in str(e.value)


def test_topk_more_guesses_than_values() -> None:
    guesses = [{"value": v, "probability": 0.2} for v in ("red", "blue", "green")]
    guesses.append({"value": "red", "probability": 0.1})
    with pytest.raises(SchemaError):
        parse("verbal-topk", [resp(json.dumps({"color": guesses}))], [COLOR3])


@pytest.mark.parametrize(
    ("choice", "error"),
    [
        (Choice("A", None), SchemaError),
        (Choice("", None), RefusalError),
        (Choice("A", (TokenLogprob("A", float("nan"), ()),)), InvalidScoreError),
        (Choice("A", (TokenLogprob("A", 0.5, ()),)), InvalidScoreError),
        (
            Choice("The", (TokenLogprob("The", -0.1, (("The", -0.1), ("It", -3.0))),)),
            UnknownValueError,
        ),
        (
            Choice("I'm sorry", (TokenLogprob("I", -0.1, (("I", -0.1),)),)),
            RefusalError,
        ),
        (Choice("A", (TokenLogprob("A", 0.0, ()),), finish_reason="refusal"), RefusalError),
    ],
)
def test_token_logprob_malformed(choice: Choice, error: type[MalformedAnswerError]) -> None:
    with pytest.raises(error) as e:
        parse("token-logprob", [VLMResponse((choice,), "m")], [COLOR3])
    assert e.value.raw == choice.text


def test_no_choices_is_a_refusal() -> None:
    for name in INTERFACES:
        with pytest.raises(RefusalError):
            get_interface(name).parse([VLMResponse((), "m")], [COLOR3])


def test_malformed_error_pickles_with_raw() -> None:
    err = SchemaError("bad shape", raw='{"x": 1}')
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is SchemaError and back.raw == '{"x": 1}' and str(back) == "bad shape"


# -- requests ---------------------------------------------------------------------------------


def test_requests_carry_prompt_schema_and_sampling() -> None:
    attrs = [COLOR3, SHAPE3]
    for name in INTERFACES:
        reqs = get_interface(name).build_requests(IMG, attrs, seed=7)
        assert all(r.interface == name and r.system_prompt for r in reqs)
        if name == "token-logprob":
            assert len(reqs) == 2
            assert [r.attributes for r in reqs] == [(COLOR3,), (SHAPE3,)]
            assert "A. red" in reqs[0].prompt and "C. square" in reqs[1].prompt
            s = reqs[0].sampling
            assert s.logprobs and s.top_logprobs == 20 and s.max_tokens == 1 and s.temperature == 0
            assert reqs[0].json_schema is None
        else:
            (r,) = reqs
            assert r.attributes == tuple(attrs)
            assert "- color: red, blue, green" in r.prompt
            assert set(r.json_schema["properties"]) == {"color", "shape"}
            assert r.sampling.seed == 7
    s = get_interface("sampling").build_requests(IMG, attrs, seed=1)[0].sampling
    assert (s.n, s.temperature) == (20, 1.0)


def test_schema_omitted_without_json_schema_capability() -> None:
    caps = Capabilities(logprobs=True, max_top_logprobs=5, n=True, json_schema=False)
    for name in INTERFACES:
        for r in get_interface(name).build_requests(IMG, [COLOR3], seed=0, capabilities=caps):
            assert r.json_schema is None
    (r,) = get_interface("token-logprob").build_requests(IMG, [COLOR3], 0, capabilities=caps)
    assert r.sampling.top_logprobs == 5


def test_sampling_falls_back_to_n_requests_with_distinct_seeds() -> None:
    caps = Capabilities(json_schema=True)  # no n
    reqs = get_interface("sampling").build_requests(IMG, [COLOR3], seed=3, capabilities=caps)
    assert len(reqs) == 20 and all(r.sampling.n == 1 for r in reqs)
    assert len({r.sampling.seed for r in reqs}) == 20
    again = get_interface("sampling").build_requests(IMG, [COLOR3], seed=3, capabilities=caps)
    assert [r.sampling.seed for r in reqs] == [r.sampling.seed for r in again]


def test_token_logprob_needs_logprobs() -> None:
    with pytest.raises(CapabilityError):
        get_interface("token-logprob").build_requests(
            IMG, [COLOR3], seed=0, capabilities=Capabilities(n=True, json_schema=True)
        )


def test_bad_attribute_lists_are_config_errors() -> None:
    itf = get_interface("direct-score")
    with pytest.raises(VlmsearchError):
        itf.build_requests(IMG, [], seed=0)
    with pytest.raises(VlmsearchError):
        itf.build_requests(IMG, [COLOR3, COLOR3], seed=0)
    with pytest.raises(VlmsearchError):
        itf.build_requests(IMG, [AttributeQuery("color", ("red",))], seed=0)
