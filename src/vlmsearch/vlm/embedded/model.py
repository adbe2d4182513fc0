"""`EmbeddedVLM`, the offline default backend: perception, failure model and the registered
answer writers (`writers`, one per interface name) behind the one `Backend` method, `complete`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.util import image_digest
from vlmsearch.vlm.base import (
    AttributeQuery,
    Capabilities,
    CapabilityError,
    Choice,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.embedded import formats as _formats  # noqa: F401 - registers the six writers
from vlmsearch.vlm.embedded.answers import (
    REFUSAL_TEXT,
    AnswerContext,
    limit_tokens,
    request_rng,
    usage_estimate,
)
from vlmsearch.vlm.embedded.config import (
    DEFAULT_PROFILE,
    PROFILE_MODELS,
    PROFILES,
    PerceptionConfig,
)
from vlmsearch.vlm.embedded.failure import reading
from vlmsearch.vlm.embedded.perception import (
    KNOWN_VALUES,
    Percept,
    distribution_from_percept,
    known_words,
    percept_of,
    prepare_prototypes,
)
from vlmsearch.vlm.embedded.perception3d import (
    asks_about_3d,
    check_perceivable_3d,
    distribution_3d,
    percept_3d,
    reads_as_3d,
)
from vlmsearch.vlm.embedded.persistent import fingerprint
from vlmsearch.vlm.embedded.reading import recognise
from vlmsearch.vlm.embedded.writers import Question, answer_writer
from vlmsearch.vlm.pixels import check_image

__all__ = [
    "PerceptionCapabilityError",
    "check_perceivable",
    "model_name",
]


class PerceptionCapabilityError(CapabilityError):
    """An attribute family (or value) the embedded VLM cannot perceive from pixels."""


def check_perceivable(attributes: Sequence[AttributeQuery]) -> None:
    """Raise `PerceptionCapabilityError` for a family the embedded VLM cannot perceive.

    The model reads a family by its name (`KNOWN_VALUES`: colour, shape, pattern, size,
    outline) and knows a fixed set of words for each (colours: the built-in ones and those
    a vocabulary file taught it). Any other family ("material", "lid colour") or value
    would be answered with a uniform distribution, which is no answer: it is refused here,
    before any request, so a study does not silently fuse nothing. A real VLM is asked
    about any family by its name and values.

    A question about `kind` is about a 3D crop (`perception3d.asks_about_3d`): it is read by
    the 3D reader, which knows colour and kind only (the 3d vocabulary's values); any other
    family or value in it is refused the same way (`perception3d.check_perceivable_3d`).
    """
    if asks_about_3d(attributes):
        reason = check_perceivable_3d(attributes)
        if reason is not None:
            raise PerceptionCapabilityError(reason)
        return
    for a in attributes:
        if a.name not in KNOWN_VALUES:
            raise PerceptionCapabilityError(
                f"the embedded VLM cannot perceive attribute {a.name!r} "
                f"({', '.join(a.values)}); it reads {', '.join(KNOWN_VALUES)} from pixels. "
                "Drop the family from the vocabulary or ask a real VLM (--backend openai)"
            )
        words = known_words(a.name)
        unknown = [v for v in a.values if v.strip().lower() not in words]
        if unknown:
            raise PerceptionCapabilityError(
                f"the embedded VLM cannot perceive {a.name} {unknown[0]!r}; it knows "
                f"{', '.join(words)}"
            )


#: What the embedded model supports (it is its own server's reference backend); it runs
#: in-process, so it is `local` (free, CPU-bound) and declares no pricing.
EMBEDDED_CAPABILITIES = Capabilities(
    logprobs=True, max_top_logprobs=20, n=True, json_schema=True, local=True
)
#: The `PerceptionConfig` fields `overrides` may set (the numeric constants).
OVERRIDABLE: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(PerceptionConfig) if f.type in ("float", float)
)


def _with_overrides(config: PerceptionConfig, overrides: Mapping[str, float]) -> PerceptionConfig:
    bad = sorted(set(overrides) - set(OVERRIDABLE))
    if bad:
        raise ConfigError(
            f"unknown embedded VLM constant(s) {', '.join(bad)}; known: {', '.join(OVERRIDABLE)}"
        )
    values: dict[str, Any] = {}
    for key, value in overrides.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"embedded VLM constant {key} must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"embedded VLM constant {key} must be finite, got {value!r}")
        values[key] = float(value)
    return dataclasses.replace(config, **values)


def model_name(profile: str, config: PerceptionConfig) -> str:
    """The model name of `config` under `profile`: the profile's, plus a digest if they differ.

    ``PROFILE_MODELS[profile]`` when `config` is the profile's; otherwise that name followed
    by ``+`` and the first 8 hex digits of a SHA-256 of the differing fields (sorted JSON),
    e.g. ``embedded-pixel-v2+1a2b3c4d``, so the response cache never mixes their answers.
    """
    base = PROFILES[profile]
    diff = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if getattr(config, f.name) != getattr(base, f.name)
    }
    if not diff:
        return PROFILE_MODELS[profile]
    text = json.dumps(diff, sort_keys=True, separators=(",", ":"), default=repr)
    return f"{PROFILE_MODELS[profile]}+{hashlib.sha256(text.encode()).hexdigest()[:8]}"


class EmbeddedVLM:
    """Offline perception VLM (the default backend): reads pixels, answers chat requests.

    `profile` picks the constants (`PROFILES`): "chat" (default) adds the failure model
    of a chat VLM to the perception, "ideal" answers from the perception alone; `config`
    replaces the profile's constants and `overrides` (e.g. `VLMConfig.overrides()`: field
    name -> number, `OVERRIDABLE`) sets some of them on top. `model` defaults to the
    profile's name (`PROFILE_MODELS`) when the constants are the profile's, and to that
    name plus a digest of the differences otherwise (`model_name`), so the response cache,
    keyed by the model name, never mixes answers of different constants.
    The constructor draws the shape and texture prototypes for 64-pixel views (about
    0.1 s, once per process); other sizes are drawn on first use and cached.
    Thread-safe: the percept cache is locked, everything else is pure.
    """

    name = "embedded"

    def __init__(
        self,
        *,
        model: str | None = None,
        config: PerceptionConfig | None = None,
        cache_size: int = 512,
        profile: str = DEFAULT_PROFILE,
        overrides: Mapping[str, float] | None = None,
    ) -> None:
        if profile not in PROFILES:
            raise ConfigError(
                f"unknown embedded VLM profile {profile!r}; known: {', '.join(PROFILES)}"
            )
        self.profile = profile
        cfg = config if config is not None else PROFILES[profile]
        self.config = _with_overrides(cfg, overrides) if overrides else cfg
        self.model = model if model is not None else model_name(profile, self.config)
        self.capabilities = EMBEDDED_CAPABILITIES
        self.cache_size = cache_size
        self._cache: OrderedDict[str, Percept] = OrderedDict()
        self._lock = threading.Lock()
        # Draw the prototypes for the default 64-px views now (shared by all instances);
        # other sizes are drawn on first use.
        prepare_prototypes(64, self.config)

    def __repr__(self) -> str:
        return f"EmbeddedVLM(model={self.model!r}, profile={self.profile!r})"

    # perception --------------------------------------------------------------------------

    def percept(self, image: np.ndarray) -> Percept:
        """Everything the model reads from `image` (cached by its `util.image_digest`)."""
        check_image(image)
        img = np.ascontiguousarray(image)
        key = image_digest(img)
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                return hit
        out = percept_of(img, self.config)
        with self._lock:
            self._cache[key] = out
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        return out

    def percept_3d(self, image: np.ndarray) -> Percept:
        """The 3D reader's percept of a crop (`perception3d.percept_3d`), cached like `percept`
        (its own keys: the same image read as a 2D view is another percept)."""
        check_image(image)
        img = np.ascontiguousarray(image)
        key = "3d:" + image_digest(img)
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                return hit
        out = percept_3d(img)
        with self._lock:
            self._cache[key] = out
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        return out

    def _percept_and_reader(
        self, image: np.ndarray, attributes: Sequence[AttributeQuery]
    ) -> tuple[Percept, Any]:
        """The percept of `image` for a question about `attributes` and its distribution
        function: the 3D reader's for a question about kind or a colour question on a crop
        that shows the floor (`perception3d.reads_as_3d`), else the 2D reader's."""
        if reads_as_3d(image, attributes):
            return self.percept_3d(image), distribution_3d
        return self.percept(image), distribution_from_percept

    def perceive(
        self, image: np.ndarray, attributes: Sequence[AttributeQuery]
    ) -> dict[str, np.ndarray]:
        """The perception distribution q over each attribute's values (in their order).

        This is the pixel reading only; the chat answers (`complete`, `reading`) add the
        profile's failure model on top of it. A question about kind, or about colour on a
        first-person crop, is read by the 3D reader (`perception3d.reads_as_3d`), any other
        by the 2D one.
        """
        p, dist = self._percept_and_reader(image, attributes)
        return {a.name: dist(p, a, self.config) for a in attributes}

    def reading(self, request: VLMRequest) -> dict[str, np.ndarray] | None:
        """The distributions `complete` writes its answer from (None if the prompt is unclear).

        Per attribute of the question: the perception q, sharpened by the quality-dependent
        overconfidence, then possibly replaced by the object's persistent misreading (keyed
        by its fingerprint) or, with the lapse probability of the measured quality, by a
        confident misreading; see the package docstring, "Failure model".
        """
        found = recognise(request.prompt, request.system_prompt, request.json_schema)
        if found is None:
            return None
        return self._reading(request, found[1])

    def _reading(self, request: VLMRequest, question: Question) -> dict[str, np.ndarray]:
        cfg = self.config
        percept, dist = self._percept_and_reader(request.image, question.attributes)
        quality = float(percept.evidence.get("quality", 0.0))
        fp = fingerprint(percept, cfg) if cfg.persistent_rate > 0.0 else None
        out = {}
        for a in question.attributes:
            q = dist(percept, a, cfg)
            out[a.name] = reading(q, a, quality, request, question.format, cfg, fp)
        return out

    # answers -----------------------------------------------------------------------------

    def check_interface(self, interface: str) -> None:
        """Raise `NoAnswerWriterError` (a `CapabilityError`) unless a writer answers `interface`.

        `query_vlm` calls this before sending: without a writer the model could only refuse
        the request, which would be counted as malformed answers, not a missing writer.
        """
        answer_writer(interface)

    def check_attributes(self, attributes: Sequence[AttributeQuery]) -> None:
        """`check_perceivable`: refuse a family the model cannot perceive (one line)."""
        check_perceivable(attributes)

    def complete(self, request: VLMRequest) -> VLMResponse:
        """Answer a chat request from its image and words only (see the package docstring).

        The registered answer writer that recognises the request writes the answer
        (`writers.AnswerWriter.write`); a request none recognises gets a polite refusal (as
        on the wire; `query_vlm` asks `check_interface` first, so an interface without a
        writer raises there instead of reading as malformed answers).
        """
        t0 = time.perf_counter()
        s = request.sampling
        if s.n < 1:
            raise ConfigError("sampling.n must be >= 1")
        found = recognise(request.prompt, request.system_prompt, request.json_schema)
        rng = request_rng(request)
        if found is None:
            choices = [Choice(text=REFUSAL_TEXT) for _ in range(s.n)]
        else:
            writer, question = found
            ctx = AnswerContext(s, rng, self.config)
            readings = self._reading(request, question)
            choices = writer.write(question, readings, ctx)
        choices = [limit_tokens(c, s.max_tokens) for c in choices]
        return VLMResponse(
            choices=tuple(choices),
            model=self.model,
            usage=usage_estimate(request, choices),
            latency_s=time.perf_counter() - t0,
        )
