"""The embedded VLM's persistent misreadings: pixel fingerprints, per-object errors, overrides.

Truth-blindness of the fingerprint is checked with the rest of the model in
`test_embedded.test_never_receives_ground_truth`.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from dataclasses import replace

import numpy as np
import pytest

from vlmsearch.config import VLMConfig
from vlmsearch.errors import ConfigError
from vlmsearch.study.targets import make_target_set
from vlmsearch.vlm import INTERFACES, AttributeQuery, EmbeddedVLM, get_interface, make_backend
from vlmsearch.vlm.embedded import (
    PROFILES,
    fingerprint,
    persistent_rate_of,
    persistent_shift,
)
from vlmsearch.vlm.query import BACKENDS, _takes_vlm
from vlmsearch.world import PAPER_VOCABULARY, degrade, render
from vlmsearch.world.render import draw_style


@pytest.fixture(scope="module")
def vlm() -> EmbeddedVLM:
    return EmbeddedVLM()


PAPER_ATTRS = [AttributeQuery(f.name, f.values) for f in PAPER_VOCABULARY]
DEFAULT = (0.0, 1.0)  # the style of an object without per-object variation
#: SHA-256 of every interface's chat answers to 40 targets (make_target_set(40, seed=12)),
#: as the chat profile wrote them before persistent misreadings existed. Recorded again once
#: under the fixed-order numerics of issue 25 (the old digest was the recording CPU's BLAS
#: kernel's); it is now the same on every machine (tests/repro/test_cross_kernel.py).
CHAT_ANSWERS_DIGEST = "04f00927ec4ad8c7f5610f2f93a60a8cdd5f95123ad6369edf7cdfbde6adf5a0"


def test_chat_profile_answers_are_bit_identical_to_before_persistent_misreadings() -> None:
    assert PROFILES["chat"].persistent_rate == PROFILES["ideal"].persistent_rate == 0.0
    vlm = EmbeddedVLM()
    h = hashlib.sha256()
    for i, r in enumerate(make_target_set(40, seed=12)):
        for name in sorted(INTERFACES):
            for req in get_interface(name).build_requests(r.image, PAPER_ATTRS, i):
                for c in vlm.complete(req).choices:
                    h.update(c.text.encode())
                    h.update(repr(c.logprobs).encode())
    assert h.hexdigest() == CHAT_ANSWERS_DIGEST


def _object_views(
    attrs: dict[str, str], style: tuple[float, float], n: int, seed: int, blur_max: float = 1.0
) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [
        degrade(render(attrs, rng, style=style), float(rng.uniform(0, blur_max)), rng)
        for _ in range(n)
    ]


def test_fingerprint_is_stable_across_views_and_differs_across_objects(vlm: EmbeddedVLM) -> None:
    kind = {"color": "green", "shape": "square", "pattern": "striped"}
    rng = np.random.default_rng(40)
    modal, shares = [], []
    for i in range(12):  # 12 objects of one kind, 8 views each at blur ~ U[0, 1]
        views_ = _object_views(kind, draw_style(1.0, rng), 8, seed=500 + i)
        fps = [fingerprint(vlm.percept(v), vlm.config) for v in views_]
        top = max(set(fps), key=fps.count)
        modal.append(top)
        shares.append(fps.count(top) / len(fps))
        assert top is not None and top.startswith("green/square/")
    assert np.mean(shares) >= 0.9, shares  # measured ~0.995 (package docstring)
    assert len(set(modal)) >= 8, modal  # pairs collide ~5 % at jitter 1
    # without per-object variation the fingerprint is the kind's
    plain = {fingerprint(vlm.percept(v), vlm.config) for v in _object_views(kind, DEFAULT, 8, 9)}
    assert plain == {"green/square/+0"}
    assert fingerprint(vlm.percept(np.full((64, 64, 3), 128, np.uint8)), vlm.config) is None


def _shape_flag(vlm: EmbeddedVLM, attrs: dict[str, str], style: tuple[float, float]) -> int | None:
    (img,) = _object_views(attrs, style, 1, seed=1, blur_max=0.0)
    return persistent_shift(fingerprint(vlm.percept(img), vlm.config), PAPER_ATTRS[1], vlm.config)


def test_a_persistently_misread_object_is_misread_in_most_views_another_is_not() -> None:
    vlm = EmbeddedVLM(profile="ideal", overrides={"persistent_rate": 0.4, "persistence": 0.85})
    attrs = {"color": "blue", "shape": "triangle", "pattern": "solid"}
    rng = np.random.default_rng(3)
    flagged = clean = None
    while flagged is None or clean is None:
        style = draw_style(1.0, rng)
        shift = _shape_flag(vlm, attrs, style)
        if shift is not None and flagged is None:
            flagged = style
        elif shift is None and clean is None:
            clean = style
    itf = get_interface("direct-probability")

    def said(style: tuple[float, float], seed: int) -> list[str]:
        out = []
        for i, img in enumerate(_object_views(attrs, style, 30, seed=seed, blur_max=0.6)):
            (req,) = itf.build_requests(img, PAPER_ATTRS, seed=i)
            q = itf.parse([vlm.complete(req)], PAPER_ATTRS)["shape"]
            out.append(PAPER_ATTRS[1].values[int(np.argmax(q))])
            assert q.max() >= 0.5  # perception or a confident misreading, never a shrug
        return out

    bad = said(flagged, 71)
    wrong = [s for s in bad if s != "triangle"]
    assert 0.6 <= len(wrong) / len(bad) < 1.0, bad  # most views, at the rate `persistence`
    assert len(set(wrong)) == 1  # ... and always as the same value
    assert said(clean, 72) == ["triangle"] * 30  # the other object: read right every time
    # the persistent readings are a function of the pixels: the chat profile at rate 0 and
    # a model with persistence 0 see the flagged object as it is
    quiet = EmbeddedVLM(profile="ideal", overrides={"persistent_rate": 0.4, "persistence": 0.0})
    (img,) = _object_views(attrs, flagged, 1, seed=5, blur_max=0.0)
    (req,) = itf.build_requests(img, PAPER_ATTRS, seed=0)
    assert json.loads(quiet.complete(req).choices[0].text)["shape"]["triangle"] >= 0.9


def test_persistent_rate_selects_nested_pairs_and_spares_colour() -> None:
    cfg = replace(PROFILES["chat"], persistent_rate=0.2)
    low = replace(cfg, persistent_rate=0.1)
    fps = [f"red/circle/{k:+d}" for k in range(-11, 12)] + [
        f"blue/square/{k:+d}" for k in range(-11, 12)
    ]
    fps += [f"green/star/{k:+d}" for k in range(-300, 300)]
    for a in PAPER_ATTRS:
        hi = {fp for fp in fps if persistent_shift(fp, a, cfg) is not None}
        lo = {fp for fp in fps if persistent_shift(fp, a, low) is not None}
        assert lo <= hi  # a lower rate misreads a subset of the pairs
        want = 0.2 * (0.5 if a.name == "color" else 1.0)
        assert abs(len(hi) / len(fps) - want) < 0.05, (a.name, len(hi) / len(fps))
        shifts = {persistent_shift(fp, a, cfg) for fp in hi}
        assert shifts == {1, 2}
    assert persistent_rate_of("color", cfg) == pytest.approx(0.1)
    assert persistent_shift(None, PAPER_ATTRS[0], cfg) is None
    assert persistent_shift("red/circle/+0", PAPER_ATTRS[0], PROFILES["chat"]) is None


def test_overrides_change_the_model_name() -> None:
    base = EmbeddedVLM()
    assert EmbeddedVLM(overrides={}).model == base.model == "embedded-pixel-v2"
    same = EmbeddedVLM(overrides={"lapse_sharp": PROFILES["chat"].lapse_sharp})
    assert same.model == base.model and same.config == PROFILES["chat"]
    a = EmbeddedVLM(overrides={"persistent_rate": 0.1})
    b = EmbeddedVLM(overrides={"persistent_rate": 0.1, "lapse_sharp": 0.005})
    assert a.config.persistent_rate == 0.1 and b.config.lapse_sharp == 0.005
    for m in (a.model, b.model):
        head, _, tail = m.partition("+")
        assert head == "embedded-pixel-v2" and len(tail) == 8 and int(tail, 16) >= 0
    assert len({base.model, a.model, b.model}) == 3
    assert EmbeddedVLM(overrides={"persistent_rate": 0.1}).model == a.model  # stable
    ideal = EmbeddedVLM(profile="ideal", overrides={"persistent_rate": 0.1})
    assert ideal.model.startswith("embedded-pixel-v2-ideal+") and ideal.model != a.model
    assert EmbeddedVLM(config=replace(PROFILES["chat"], persistence=0.5)).model != base.model
    assert EmbeddedVLM(model="mine", overrides={"persistent_rate": 0.1}).model == "mine"
    with pytest.raises(ConfigError, match="unknown embedded VLM constant"):
        EmbeddedVLM(overrides={"persistant_rate": 0.1})
    with pytest.raises(ConfigError):
        EmbeddedVLM(overrides={"persistent_rate": "high"})  # type: ignore[dict-item]
    with pytest.raises(ConfigError):
        EmbeddedVLM(overrides={"persistent_rate": float("nan")})


def test_make_backend_passes_the_vlm_section_to_the_embedded_backends() -> None:
    params = list(inspect.signature(make_backend).parameters)
    assert params == ["name", "model", "base_url", "vlm", "options"]
    plain = make_backend("embedded", vlm=VLMConfig())
    assert plain.model == "embedded-pixel-v2" and plain.config == PROFILES["chat"]  # type: ignore[attr-defined]
    fitted = VLMConfig(persistent_rate=0.1, persistence=0.85, lapse_sharp=0.005)
    be = make_backend("embedded", model=None, base_url=None, vlm=fitted)
    cfg = be.config  # type: ignore[attr-defined]
    assert (cfg.persistent_rate, cfg.persistence, cfg.lapse_sharp) == (0.1, 0.85, 0.005)
    assert cfg.lapse_degraded == PROFILES["chat"].lapse_degraded
    assert be.model == EmbeddedVLM(overrides=fitted.overrides()).model != plain.model
    ideal = make_backend("embedded", vlm=VLMConfig(profile="ideal"))
    assert ideal.model == "embedded-pixel-v2-ideal"
    forced = make_backend("embedded-ideal", vlm=VLMConfig(profile="chat", persistent_rate=0.1))
    assert forced.profile == "ideal" and forced.config.persistent_rate == 0.1  # type: ignore[attr-defined]
    assert forced.config.lapse_sharp == 0.0 and forced.model.startswith("embedded-pixel-v2-ideal+")  # type: ignore[attr-defined]
    assert make_backend("embedded", "named", vlm=fitted).model == "named"
    # the OpenAI-compatible backend never sees the section
    assert _takes_vlm(BACKENDS["embedded"]) and not _takes_vlm(BACKENDS["openai"])
    pytest.importorskip("openai")
    remote = make_backend("openai", "m", "http://127.0.0.1:1/v1", vlm=fitted)
    assert remote.model == "m"  # type: ignore[attr-defined]
