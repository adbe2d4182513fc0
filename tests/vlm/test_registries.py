"""Extending the VLM layer: a new interface is one class and a registration (prompt, schema,
parser), the embedded VLM answers it once it has an answer writer registered on its side,
backends come from a registry and declare what they are (local, pricing) as capabilities."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry
from vlmsearch.util import image_digest
from vlmsearch.vlm import (
    BACKENDS,
    INTERFACES,
    AttributeQuery,
    CachedBackend,
    Capabilities,
    CapabilityError,
    Choice,
    ElicitationInterface,
    EmbeddedVLM,
    Pricing,
    ResponseCache,
    SchemaError,
    VLMRequest,
    VLMResponse,
    get_interface,
    interface_names,
    is_local,
    make_backend,
    query_vlm,
    read_question,
    request_key,
)
from vlmsearch.vlm.cache_codec import capabilities_from_dict
from vlmsearch.vlm.embedded import (
    ANSWER_WRITERS,
    REFUSAL_TEXT,
    AnswerContext,
    JSONAnswerWriter,
    NoAnswerWriterError,
    Question,
    register_answer_writer,
)
from vlmsearch.vlm.interfaces.base import attribute_block, object_schema
from vlmsearch.vlm.interfaces.parsing import value_index
from vlmsearch.world import PAPER_VOCABULARY, render

ATTRS = [AttributeQuery(f.name, tuple(f.values)) for f in PAPER_VOCABULARY]
TRUTH = {"color": "green", "shape": "circle", "pattern": "striped"}


@dataclass(frozen=True)
class RankValues(ElicitationInterface):
    """A toy interface: rank every value, most likely first; q_v proportional to 2^-rank."""

    name: ClassVar[str] = "toy-ranking"

    def _prompt(self, attributes: Sequence[AttributeQuery]) -> str:
        return (
            "For each attribute below, rank the possible values from the most to the least "
            "likely description of the object in the image.\n\n"
            f"Attributes and their possible values:\n{attribute_block(attributes)}\n\n"
            "Answer with a JSON object mapping each attribute to its values, most likely first."
        )

    def _schema(self, attributes: Sequence[AttributeQuery]) -> dict[str, Any]:
        return object_schema(
            {
                a.name: {"type": "array", "items": {"type": "string", "enum": list(a.values)}}
                for a in attributes
            }
        )

    def _parse_entry(self, entry: Any, attr: AttributeQuery, raw: str) -> np.ndarray:
        if not isinstance(entry, list):
            raise SchemaError(f"{attr.name}: expected a list of values", raw)
        order = [value_index(attr, v, raw) for v in entry]
        if sorted(order) != list(range(len(attr.values))):
            raise SchemaError(f"{attr.name}: rank every value once", raw)
        w = np.empty(len(attr.values))
        w[order] = 0.5 ** np.arange(len(order))
        return w / w.sum()


class RankWriter(JSONAnswerWriter):
    """How the embedded VLM answers the toy interface: its values sorted by the reading."""

    marker: ClassVar[re.Pattern[str] | None] = re.compile(r"rank the possible values", re.I)

    def entry(
        self, attribute: AttributeQuery, r: np.ndarray, question: Question, ctx: AnswerContext
    ) -> Any:
        return [attribute.values[int(i)] for i in np.argsort(-r, kind="stable")]


class Ranker:
    """A backend that is not the embedded VLM: it ranks by the words of the prompt alone."""

    name = "ranker"
    model = "ranker-1"
    capabilities = Capabilities(json_schema=True)

    def complete(self, request: VLMRequest) -> VLMResponse:
        return VLMResponse(
            (Choice(json.dumps({a.name: list(a.values) for a in request.attributes})),),
            self.model,
        )


@pytest.fixture()
def toy_interface() -> Any:
    INTERFACES.register("toy-ranking", RankValues)
    try:
        yield RankValues
    finally:
        INTERFACES.unregister("toy-ranking")


@pytest.fixture()
def toy_writer(toy_interface: Any) -> Any:
    register_answer_writer("toy-ranking")(RankWriter)
    try:
        yield RankWriter
    finally:
        ANSWER_WRITERS.unregister("toy-ranking")


def test_a_new_interface_is_prompt_schema_and_parser(toy_interface: Any) -> None:
    # no embedded code: any other backend is asked and parsed through the class alone
    img = render(TRUTH, np.random.default_rng(3))
    result = query_vlm(Ranker(), "toy-ranking", img, ATTRS, seed=0)
    assert result.ok and result.interface == "toy-ranking", result.error
    for a in ATTRS:
        assert result.distributions[a.name] == pytest.approx(
            0.5 ** np.arange(len(a.values)) / (0.5 ** np.arange(len(a.values))).sum()
        )
    assert "toy-ranking" not in ANSWER_WRITERS


def test_the_embedded_vlm_refuses_an_interface_without_writer_with_a_typed_error(
    toy_interface: Any, tmp_path: Path
) -> None:
    img = render(TRUTH, np.random.default_rng(3))
    vlm = EmbeddedVLM()
    with pytest.raises(NoAnswerWriterError, match="no answer writer for interface 'toy-ranking'"):
        query_vlm(vlm, "toy-ranking", img, ATTRS, seed=0)
    with pytest.raises(NoAnswerWriterError, match="register_answer_writer"):
        vlm.check_interface("toy-ranking")
    # a capability error: the setup is wrong, not one answer (query_vlm raises, never counts)
    assert issubclass(NoAnswerWriterError, CapabilityError)
    cached = CachedBackend(vlm, tmp_path / "c.sqlite")
    with pytest.raises(NoAnswerWriterError):
        query_vlm(cached, "toy-ranking", img, ATTRS, seed=0)
    assert len(cached.cache) == 0  # refused before any request was sent
    # the answer itself reads the words only, as on the wire: a request it cannot read is
    # refused in text, whatever interface name it carries
    (req,) = get_interface("toy-ranking").build_requests(img, ATTRS, 0)
    assert vlm.complete(req).choices[0].text == REFUSAL_TEXT
    for name in interface_names()[:-1]:
        vlm.check_interface(name)  # the paper's six have writers


def test_the_embedded_vlm_answers_a_new_interface_through_its_registered_writer(
    toy_writer: Any,
) -> None:
    assert interface_names()[-1] == "toy-ranking"  # after the paper's six
    img = render(TRUTH, np.random.default_rng(3))
    vlm = EmbeddedVLM(profile="ideal")  # no failure model: the answer is the perception's
    result = query_vlm(vlm, "toy-ranking", img, ATTRS, seed=0)
    assert result.ok and result.interface == "toy-ranking", result.error
    q = vlm.perceive(img, ATTRS)
    answer = json.loads(result.raw[0])
    for a in ATTRS:
        assert answer[a.name] == [a.values[int(i)] for i in np.argsort(-q[a.name], kind="stable")]
        assert a.values[int(np.argmax(result.distributions[a.name]))] == TRUTH[a.name]
    # read from the words alone, as the server sees it; the chat profile answers it too
    (req,) = get_interface("toy-ranking").build_requests(img, ATTRS, 0)
    assert read_question(req.prompt, req.system_prompt) == Question("toy-ranking", tuple(ATTRS))
    wire = replace(req, interface="", attributes=())
    assert vlm.complete(wire).choices == vlm.complete(req).choices
    assert query_vlm(EmbeddedVLM(), "toy-ranking", img, ATTRS, seed=1).ok


def test_a_writer_needs_no_interface_class_and_registers_once(toy_writer: Any) -> None:
    # the writer reads the words alone: with the interface class unregistered it still answers
    img = render(TRUTH, np.random.default_rng(3))
    (req,) = RankValues().build_requests(img, ATTRS, 0)
    INTERFACES.unregister("toy-ranking")
    assert "toy-ranking" not in interface_names()
    answer = json.loads(EmbeddedVLM(profile="ideal").complete(req).choices[0].text)
    assert answer["color"][0] == "green"
    with pytest.raises(ConfigError, match="already registered"):
        register_answer_writer("toy-ranking")(type("Other", (RankWriter,), {}))
    with pytest.raises(TypeError, match="subclass AnswerWriter"):
        register_answer_writer("not-a-writer")(RankValues)  # type: ignore[type-var]


def test_the_first_format_named_in_the_text_wins() -> None:
    block = attribute_block(ATTRS[:1])
    both = f"Give an integer score from 0 to 10; do not give your best guess.\n{block}"
    assert read_question(both).format == "direct-score"  # type: ignore[union-attr]
    swapped = f"Give your best guess, not an integer score from 0 to 10.\n{block}"
    assert read_question(swapped).format == "verbal-top1"  # type: ignore[union-attr]
    assert read_question(f"Describe the object.\n{block}") is None


def test_backends_are_a_registry() -> None:
    assert isinstance(BACKENDS, Registry) and BACKENDS.group == "vlmsearch.backends"

    class Echo:
        name = "echo"
        capabilities = Capabilities(json_schema=True, local=True)

        def __init__(self, model: str) -> None:
            self.model = model

        def complete(self, request: VLMRequest) -> VLMResponse:
            return VLMResponse((Choice("{}"),), self.model)

    BACKENDS.register("echo-test", lambda model=None, base_url=None, **kw: Echo(model or "e"))
    try:
        assert "echo-test" in BACKENDS and "echo-test" in list(BACKENDS)
        assert make_backend("echo-test", model="m1").model == "m1"
    finally:
        BACKENDS.unregister("echo-test")
    assert "echo-test" not in BACKENDS


def test_local_is_a_capability(tmp_path: Path) -> None:
    vlm = make_backend("embedded")
    assert vlm.capabilities.local and vlm.capabilities.pricing is None and is_local(vlm)
    assert is_local(make_backend("embedded-ideal"))
    assert is_local(CachedBackend(vlm, tmp_path / "c.sqlite"))  # wrappers keep it
    assert not is_local(object()) and not Capabilities().local


def test_cache_records_capabilities_with_pricing(tmp_path: Path) -> None:
    caps = Capabilities(json_schema=True, pricing=Pricing(0.15, 0.6))
    with ResponseCache(tmp_path / "c.sqlite") as cache:
        cache.put_by_key(
            "k", VLMResponse((Choice("x"),), "m"), backend="b", model="m", capabilities=caps
        )
        assert cache.recorded_backends() == {("b", "m"): caps}
    # rows written before `local` and `pricing` existed, and fields from a newer version
    old = {"logprobs": True, "max_top_logprobs": 20, "n": True, "json_schema": True}
    assert capabilities_from_dict(old) == Capabilities(True, 20, True, True)
    assert capabilities_from_dict({**old, "from_the_future": 1}) == Capabilities(
        True, 20, True, True
    )


def test_request_key_is_unchanged() -> None:
    """The key hashes the image by `util.image_digest`, which is the digest it always used,
    so caches written before keep hitting."""
    img = render(TRUTH, np.random.default_rng(5))
    (req,) = get_interface("verbal-topk").build_requests(img, ATTRS, seed=4)
    a = np.ascontiguousarray(req.image)
    old_hash = hashlib.sha256(repr((a.shape, str(a.dtype))).encode() + a.tobytes()).hexdigest()
    assert image_digest(req.image) == old_hash
    payload = {
        "backend": "embedded",
        "model": "embedded-pixel-v2",
        "interface": req.interface,
        "system": req.system_prompt,
        "prompt": req.prompt,
        "schema": req.json_schema,
        "image": old_hash,
        "sampling": dataclasses.asdict(req.sampling),
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    expected = hashlib.sha256(text.encode("utf-8")).hexdigest()
    assert request_key("embedded", "embedded-pixel-v2", req) == expected


def test_the_extending_page_example_runs_as_written() -> None:
    """docs/extending.md's interface and its embedded answer writer, executed as written."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "extending.md").read_text()
    section = text[text.index("## An elicitation interface") :]
    itf_code, writer_code = re.findall(r"```python\n(.*?)```", section, re.S)[:2]
    scope: dict[str, Any] = {}
    img = render(TRUTH, np.random.default_rng(3))
    try:
        exec(compile(itf_code, "extending.md", "exec"), scope)
        with pytest.raises(NoAnswerWriterError):
            query_vlm(EmbeddedVLM(), "ranking", img, ATTRS, seed=0)
        exec(compile(writer_code, "extending.md", "exec"), scope)
        result = query_vlm(EmbeddedVLM(profile="ideal"), "ranking", img, ATTRS, seed=0)
        assert result.ok, result.error
        for a in ATTRS:
            assert a.values[int(np.argmax(result.distributions[a.name]))] == TRUTH[a.name]
    finally:
        INTERFACES.unregister("ranking")
        ANSWER_WRITERS.unregister("ranking")
