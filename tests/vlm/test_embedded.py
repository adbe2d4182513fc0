"""The embedded VLM: pixel-only perception accuracy, blur behaviour, chat contract, determinism."""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import pkgutil
from dataclasses import replace

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.vlm import (
    INTERFACES,
    AttributeQuery,
    EmbeddedVLM,
    RefusalError,
    SamplingParams,
    TruncatedError,
    VLMRequest,
    get_interface,
    make_backend,
    query_vlm,
    read_question,
)
from vlmsearch.vlm.embedded import (
    PROFILES,
    REFUSAL_TEXT,
    lapse_probability,
    misread,
)
from vlmsearch.world import DEFAULT_VOCABULARY, PAPER_VOCABULARY, degrade, render

VOCAB = DEFAULT_VOCABULARY
ATTRS = [AttributeQuery(f.name, f.values) for f in VOCAB]


@pytest.fixture(scope="module")
def vlm() -> EmbeddedVLM:
    return EmbeddedVLM()


def views(n: int, blur: float, seed: int) -> list[tuple[dict[str, str], np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        truth = {f.name: f.values[int(rng.integers(f.k))] for f in VOCAB}
        out.append((truth, degrade(render(truth, rng), blur, rng)))
    return out


def accuracy_and_confidence(
    vlm: EmbeddedVLM, data: list[tuple[dict[str, str], np.ndarray]]
) -> tuple[dict[str, float], dict[str, float]]:
    hits = {a.name: 0 for a in ATTRS}
    conf = {a.name: 0.0 for a in ATTRS}
    for truth, img in data:
        dists = vlm.perceive(img, ATTRS)
        for a in ATTRS:
            q = dists[a.name]
            hits[a.name] += a.values[int(np.argmax(q))] == truth[a.name]
            conf[a.name] += float(q.max())
    n = len(data)
    return {k: v / n for k, v in hits.items()}, {k: v / n for k, v in conf.items()}


# -- perception ------------------------------------------------------------------------------


def test_sharp_accuracy_at_least_95_percent_per_attribute(vlm: EmbeddedVLM) -> None:
    acc, _ = accuracy_and_confidence(vlm, views(300, 0.0, seed=101))
    assert all(v >= 0.95 for v in acc.values()), acc


def test_blur_hurts_texture_first_then_shape_colour_last(vlm: EmbeddedVLM) -> None:
    acc, conf = accuracy_and_confidence(vlm, views(200, 1.0, seed=202))
    assert acc["color"] >= 0.95
    assert acc["pattern"] <= acc["color"] - 0.3, acc
    assert conf["pattern"] < conf["shape"] < conf["color"], conf
    _, conf_sharp = accuracy_and_confidence(vlm, views(100, 0.0, seed=203))
    assert conf["pattern"] < conf_sharp["pattern"] - 0.3
    assert conf["shape"] < conf_sharp["shape"]


def test_distributions_are_valid_and_follow_value_order(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.2, seed=5)
    for vocab in (VOCAB, PAPER_VOCABULARY):
        attrs = [AttributeQuery(f.name, f.values) for f in vocab]
        for q in vlm.perceive(img, attrs).values():
            assert q.shape[0] in (3, 4, 6) and np.all(q >= 0) and q.sum() == pytest.approx(1.0)
    colour = AttributeQuery("color", VOCAB["color"].values)
    rev = AttributeQuery("color", colour.values[::-1])
    a, b = vlm.perceive(img, [colour])["color"], vlm.perceive(img, [rev])["color"]
    np.testing.assert_allclose(a, b[::-1])


def test_unknown_words_and_empty_images(vlm: EmbeddedVLM) -> None:
    rng = np.random.default_rng(0)
    red = render({"color": "red", "shape": "circle", "pattern": "solid"}, rng)
    q = vlm.perceive(red, [AttributeQuery("color", ("pink", "red", "teal"))])["color"]
    assert q.argmax() == 1
    q = vlm.perceive(red, [AttributeQuery("material", ("wooden", "metallic"))])["material"]
    np.testing.assert_allclose(q, [0.5, 0.5])  # cannot perceive: uniform
    q = vlm.perceive(red, [AttributeQuery("size", ("small", "large"))])["size"]
    assert q.argmax() == 1  # drawn at today's (the large) radius
    grey = np.full((64, 64, 3), 128, np.uint8)
    for q in vlm.perceive(grey, ATTRS).values():
        np.testing.assert_allclose(q, np.full(q.size, 1.0 / q.size))
    wide = render({"color": "blue", "shape": "square", "pattern": "striped"}, rng, size=96)
    wide = np.pad(wide, ((0, 0), (20, 20), (0, 0)), mode="edge")  # non-square: centre crop
    d = vlm.perceive(wide, ATTRS)
    assert [a.values[int(d[a.name].argmax())] for a in ATTRS] == ["blue", "square", "striped"]


def test_other_image_sizes(vlm: EmbeddedVLM) -> None:
    rng = np.random.default_rng(9)
    for size in (48, 128):
        truth = {"color": "green", "shape": "triangle", "pattern": "checkerboard"}
        d = vlm.perceive(render(truth, rng, size=size), ATTRS)
        assert {a.name: a.values[int(d[a.name].argmax())] for a in ATTRS} == truth


# -- the chat contract -----------------------------------------------------------------------


def server_view(req: VLMRequest) -> VLMRequest:
    """What the OpenAI-compatible server rebuilds from chat: no interface, no attributes."""
    return replace(req, interface="", attributes=())


@pytest.mark.parametrize("name", list(INTERFACES))
def test_answers_read_only_image_and_words(vlm: EmbeddedVLM, name: str) -> None:
    (_, img), *_ = views(1, 0.4, seed=11)
    for req in get_interface(name).build_requests(img, ATTRS, seed=3):
        a, b = vlm.complete(req), vlm.complete(server_view(req))
        assert a.choices == b.choices
        no_schema = vlm.complete(replace(server_view(req), json_schema=None))
        assert no_schema.choices == a.choices  # the prompt alone is enough


@pytest.mark.parametrize("name", list(INTERFACES))
def test_prompt_reader_recognises_every_interface(name: str) -> None:
    itf = get_interface(name)
    for req in itf.build_requests(np.zeros((64, 64, 3), np.uint8), ATTRS, seed=0):
        q = read_question(req.prompt, req.system_prompt, None)
        assert q is not None and q.format == name
        assert q.attributes == req.attributes
        if name == "token-logprob":
            assert q.labels == tuple("ABCDEF"[: len(req.attributes[0].values)])
        if req.json_schema is not None:  # the schema alone says it too
            qs = read_question("Look at the image.", "", req.json_schema)
            assert qs is not None and qs.format == name and qs.attributes == req.attributes


def test_unreadable_prompt_gets_a_polite_refusal(vlm: EmbeddedVLM) -> None:
    img = np.full((64, 64, 3), 128, np.uint8)
    req = VLMRequest(img, (), "", "Tell me a joke about robots.", sampling=SamplingParams(n=2))
    r = vlm.complete(req)
    assert [c.text for c in r.choices] == [REFUSAL_TEXT, REFUSAL_TEXT]
    with pytest.raises(RefusalError):
        get_interface("direct-score").parse([r], ATTRS)


def test_swapping_value_order_permutes_the_answer(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.7, seed=12)
    perm = [3, 0, 5, 1, 4, 2]
    colour = ATTRS[0]
    swapped = AttributeQuery("color", tuple(colour.values[i] for i in perm))
    for name in ("direct-score", "direct-probability", "token-logprob"):
        itf = get_interface(name)
        a = itf.parse([vlm.complete(r) for r in itf.build_requests(img, [colour], 0)], [colour])
        b = itf.parse([vlm.complete(r) for r in itf.build_requests(img, [swapped], 0)], [swapped])
        np.testing.assert_allclose(b["color"], a["color"][perm], atol=1e-12)


def test_never_receives_ground_truth() -> None:
    ctor = inspect.signature(EmbeddedVLM.__init__).parameters
    assert set(ctor) == {"self", "model", "config", "cache_size", "profile", "overrides"}
    assert list(inspect.signature(EmbeddedVLM.complete).parameters) == ["self", "request"]
    assert list(inspect.signature(EmbeddedVLM.perceive).parameters) == [
        "self",
        "image",
        "attributes",
    ]
    import vlmsearch.vlm.embedded as emb
    import vlmsearch.vlm.interfaces as itfs

    # every module of the embedded model (its answer writers among them) and of the
    # interfaces: no code path touches the scenario, none reads what the wire format does
    # not carry
    modules = [
        emb,
        *(
            importlib.import_module(f"{emb.__name__}.{m.name}")
            for m in pkgutil.iter_modules(emb.__path__)
        ),
    ]
    assert len(modules) >= 6
    for mod in modules:
        src = inspect.getsource(mod)
        assert "scenario" not in src.split('"""', 2)[2], mod.__name__
        assert "request.attributes" not in src and "request.interface" not in src, mod.__name__
    for m in pkgutil.iter_modules(itfs.__path__):
        src = inspect.getsource(importlib.import_module(f"{itfs.__name__}.{m.name}"))
        assert "request.attributes" not in src and "request.interface" not in src, m.name
    # the persistent misreadings key on a fingerprint of the percept, i.e. of the pixels:
    # no embedded module imports the world beyond colour words and drawing constants (not
    # the scenario, the simulator, the config, nor the world's per-object styles)
    world_names: set[str] = set()
    for mod in modules:
        for node in ast.walk(ast.parse(inspect.getsource(mod))):
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("vlmsearch.world") for a in node.names)
                assert not any(a.name.startswith("vlmsearch.config") for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("vlmsearch.config"), mod.__name__
                if node.module.startswith("vlmsearch.world"):
                    assert node.module in (
                        "vlmsearch.world.attributes",
                        "vlmsearch.world.colors",  # colour words (and those a file taught)
                        "vlmsearch.world.render",
                        # the 3D reader renders its reference split (prototypes, trained
                        # on that split's truth once per process; inference reads pixels)
                        "vlmsearch.world3d.targets",
                    )
                    world_names |= {a.name for a in node.names}
    assert not world_names & {"DEFAULT_STYLE", "HUE_STYLE_FRACTION", "SIZE_STYLE", "draw_style"}
    assert not any("style" in n.lower() or "Candidate" in n for n in world_names), world_names
    persistent = importlib.import_module(f"{emb.__name__}.persistent")
    assert "vlmsearch.world" not in inspect.getsource(persistent)
    assert list(inspect.signature(emb.fingerprint).parameters) == ["percept", "cfg"]
    assert list(inspect.signature(emb.persistent_shift).parameters) == ["fp", "attribute", "cfg"]


def test_deterministic_and_seeded(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.85, seed=13)
    (req,) = get_interface("sampling").build_requests(img, ATTRS, seed=5)
    a = vlm.complete(req)
    b = EmbeddedVLM().complete(req)  # a fresh instance answers the same
    assert a.choices == b.choices and len(a.choices) == 20
    others = [vlm.complete(replace(req, sampling=replace(req.sampling, seed=s))) for s in (6, 7)]
    assert any(o.choices != a.choices for o in others)


def test_token_logprob_answer_shape(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.0, seed=14)
    (req, *_) = get_interface("token-logprob").build_requests(img, ATTRS, seed=0)
    r = vlm.complete(req)
    (choice,) = r.choices
    assert choice.text in "ABCDEF" and len(choice.text) == 1 and choice.logprobs is not None
    top = choice.logprobs[0].top
    assert len(top) == 20 and {t for t, _ in top} >= set("ABCDEF")
    assert [lp for _, lp in top] == sorted((lp for _, lp in top), reverse=True)
    assert sum(np.exp([lp for _, lp in top])) == pytest.approx(1.0, abs=1e-6)
    few = vlm.complete(replace(req, sampling=replace(req.sampling, top_logprobs=2)))
    assert len(few.choices[0].logprobs[0].top) == 2
    sampled = vlm.complete(replace(req, sampling=replace(req.sampling, n=5, temperature=1.0)))
    assert len(sampled.choices) == 5
    plain = vlm.complete(replace(req, sampling=replace(req.sampling, logprobs=False)))
    assert plain.choices[0].logprobs is None


def test_json_answers_follow_the_format(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.6, seed=15)
    get = {n: vlm.complete(get_interface(n).build_requests(img, ATTRS, 0)[0]) for n in INTERFACES}
    score = json.loads(get["direct-score"].choices[0].text)
    assert all(isinstance(v, int) and 0 <= v <= 10 for d in score.values() for v in d.values())
    assert all(max(d.values()) == 10 for d in score.values())
    prob = json.loads(get["direct-probability"].choices[0].text)
    assert all(round(v, 2) == v for d in prob.values() for v in d.values())
    top1 = json.loads(get["verbal-top1"].choices[0].text)
    assert all(
        0.5 <= d["confidence"] <= 1 and round(d["confidence"] * 20, 6) % 1 == 0
        for d in top1.values()
    )
    topk = json.loads(get["verbal-topk"].choices[0].text)
    assert all(len(g) == 3 and sum(x["probability"] for x in g) <= 1 + 1e-9 for g in topk.values())
    samples = [json.loads(c.text) for c in get["sampling"].choices]
    assert len(samples) == 20 and all(set(s) == {"color", "shape", "pattern"} for s in samples)


def test_max_tokens_truncates_like_a_chat_model(vlm: EmbeddedVLM) -> None:
    (_, img), *_ = views(1, 0.0, seed=16)
    (req,) = get_interface("direct-score").build_requests(img, ATTRS, 0)
    r = vlm.complete(replace(req, sampling=replace(req.sampling, max_tokens=10)))
    assert r.choices[0].finish_reason == "length" and len(r.choices[0].text) == 40
    with pytest.raises(TruncatedError):
        get_interface("direct-score").parse([r], ATTRS)
    assert r.usage.prompt_tokens > 85 and r.usage.completion_tokens >= 1


# -- the failure model (profile "chat") ------------------------------------------------------


@pytest.fixture(scope="module")
def ideal() -> EmbeddedVLM:
    return EmbeddedVLM(profile="ideal")


def answer_stats(
    vlm: EmbeddedVLM, data: list[tuple[dict[str, str], np.ndarray]], seed: int = 0
) -> tuple[dict[str, float], int]:
    """Direct-Score answer accuracy per attribute, and the number of confident (>= 0.9) errors."""
    hits = {a.name: 0 for a in ATTRS}
    confident_wrong = 0
    for i, (truth, img) in enumerate(data):
        dists = query_vlm(vlm, "direct-score", img, ATTRS, seed=seed + i).distributions
        assert dists is not None
        for a in ATTRS:
            q = dists[a.name]
            right = a.values[int(np.argmax(q))] == truth[a.name]
            hits[a.name] += right
            confident_wrong += (not right) and q.max() >= 0.9
    return {k: v / len(data) for k, v in hits.items()}, confident_wrong


def test_profiles_models_and_backends(vlm: EmbeddedVLM, ideal: EmbeddedVLM) -> None:
    assert vlm.profile == "chat" and vlm.config == PROFILES["chat"]
    assert (vlm.model, ideal.model) == ("embedded-pixel-v2", "embedded-pixel-v2-ideal")
    assert make_backend("embedded").model == vlm.model  # type: ignore[attr-defined]
    built = make_backend("embedded-ideal")
    assert built.model == ideal.model and built.config == PROFILES["ideal"]  # type: ignore[attr-defined]
    assert built.name == vlm.name == "embedded"
    with pytest.raises(ConfigError, match="profile"):
        EmbeddedVLM(profile="dreamy")
    # the ideal profile answers from the perception itself
    for _, img in views(5, 0.9, seed=30):
        for req in get_interface("direct-probability").build_requests(img, ATTRS, seed=1):
            reading = ideal.reading(req)
            assert reading is not None
            for a, q in ideal.perceive(img, ATTRS).items():
                np.testing.assert_array_equal(reading[a], q)


def test_chat_answers_keep_sharp_accuracy_at_least_95_percent(vlm: EmbeddedVLM) -> None:
    acc, _ = answer_stats(vlm, views(300, 0.0, seed=101))
    assert all(v >= 0.95 for v in acc.values()), acc
    assert min(acc.values()) < 1.0  # ... but not perfect: lapses happen on sharp views too


def test_chat_answers_make_confident_mistakes_on_degraded_views(
    vlm: EmbeddedVLM, ideal: EmbeddedVLM
) -> None:
    data = views(200, 1.0, seed=202)
    acc, confident_wrong = answer_stats(vlm, data)
    acc_ideal, confident_wrong_ideal = answer_stats(ideal, data)
    assert acc["pattern"] <= acc["color"] - 0.3, acc  # texture still degrades first
    assert acc["color"] < acc_ideal["color"] and acc["shape"] < acc_ideal["shape"]
    assert confident_wrong >= confident_wrong_ideal + 40, (confident_wrong, confident_wrong_ideal)


def test_lapse_probability_grows_as_measured_quality_falls() -> None:
    cfg = PROFILES["chat"]
    qualities = np.linspace(1.0, 0.0, 21)
    for family in ("color", "shape", "pattern", None):
        p = [lapse_probability(float(q), family, cfg) for q in qualities]
        assert np.all(np.diff(p) >= 0) and p[0] == p[1] and p[-1] == p[-2]
    assert lapse_probability(0.9, "shape", cfg) == pytest.approx(cfg.lapse_sharp)
    assert lapse_probability(0.0, "shape", cfg) == pytest.approx(cfg.lapse_degraded)
    assert lapse_probability(0.0, "color", cfg) < lapse_probability(0.0, "shape", cfg)
    assert lapse_probability(0.0, "shape", PROFILES["ideal"]) == 0.0


def test_misread_is_a_confident_reading_of_another_value() -> None:
    cfg = PROFILES["chat"]
    p = np.array([0.01, 0.9, 0.06, 0.03])
    picked = set()
    for u_value in np.linspace(0.0, 0.999, 40):
        for u_doubt in (0.0, 0.5, 0.999):
            r = misread(p, float(u_value), float(u_doubt), cfg)
            assert r.sum() == pytest.approx(1.0) and np.all(r >= 0)
            v = int(np.argmax(r))
            assert v != 1 and 0.5 <= r[v] <= 0.98 + 1e-9
            assert int(np.argsort(-r)[1]) == 1  # the doubt goes mostly to what was seen
            picked.add(v)
    assert picked == {0, 2, 3}  # every other value can be misread
    # the runner-up is the most frequent misreading
    counts = np.bincount(
        [int(np.argmax(misread(p, u, 0.5, cfg))) for u in np.linspace(0, 0.999, 300)], minlength=4
    )
    assert counts.argmax() == 2


def test_lapses_are_per_request_and_seed() -> None:
    """Same request, same answer; another seed may lapse differently, at the modelled rate."""
    vlm = EmbeddedVLM()
    paper = [AttributeQuery(f.name, f.values) for f in PAPER_VOCABULARY]
    rng = np.random.default_rng(7)
    truth = {"color": "red", "shape": "square", "pattern": "solid"}
    img = degrade(render(truth, rng), 1.0, rng)
    seen = vlm.perceive(img, paper)["shape"]
    assert paper[1].values[int(np.argmax(seen))] == "square"  # perception reads it right
    itf = get_interface("direct-score")
    lapsed = 0
    n = 400
    for seed in range(n):
        (req,) = itf.build_requests(img, paper, seed=seed)
        a = vlm.complete(req)
        assert vlm.complete(req).choices == a.choices  # deterministic per request
        shape = json.loads(a.choices[0].text)["shape"]
        lapsed += max(shape, key=shape.get) != "square"
    quality = float(vlm.percept(img).evidence["quality"])
    p = lapse_probability(quality, "shape", vlm.config)
    assert 0.15 < p <= 0.25
    assert abs(lapsed / n - p) < 4 * np.sqrt(p * (1 - p) / n), (lapsed, p)


def test_sampling_shares_the_misreading_across_its_samples() -> None:
    vlm = EmbeddedVLM()
    paper = [AttributeQuery(f.name, f.values) for f in PAPER_VOCABULARY]
    rng = np.random.default_rng(8)
    img = degrade(render({"color": "blue", "shape": "circle", "pattern": "solid"}, rng), 1.0, rng)
    assert vlm.perceive(img, paper)["shape"].max() > 0.99  # perception alone: always circle
    itf = get_interface("sampling")
    repeats, lapses = [], 0
    for seed in range(60):
        (req,) = itf.build_requests(img, paper, seed=seed)
        reading = vlm.reading(req)
        assert reading is not None
        said = paper[1].values[int(np.argmax(reading["shape"]))]
        samples = [json.loads(c.text)["shape"] for c in vlm.complete(req).choices]
        if said == "circle":
            assert samples.count("circle") >= 18
            continue
        lapses += 1  # a lapse: the 20 samples keep coming back to the misread shape
        assert samples.count(said) >= 5, (said, samples)
        repeats.append(samples.count(said) / len(samples))
    assert lapses >= 3 and np.mean(repeats) >= 0.7, repeats
