"""One VLM query as studies and episodes make it: image + attributes -> distributions or an error.

`query_vlm` builds the interface's requests for the backend's capabilities, sends
them, and parses the answers. A malformed answer does not raise: it comes back in
`QueryResult.error` (the caller counts a failed query and fuses nothing).
`BackendError`, `CapabilityError` and `CacheMissError` still raise, because they
mean the setup is wrong, not that one answer was bad. `make_backend` builds a
backend by name from the `BACKENDS` registry: `embedded` (the offline VLM with its
chat failure model, the default), `embedded-ideal` (the same perception without
failure model; model name "embedded-pixel-v2-ideal", so its cached answers never
mix with the default's) or `openai`; third-party packages add backends through the
entry-point group ``vlmsearch.backends`` (a factory taking `model=`, `base_url=`
and options, returning a `Backend`). A preset's `vlm` section (`VLMConfig`) reaches the
factories that declare a `vlm` parameter (the embedded ones: profile and failure-model
constants); the others, `openai` among them, never see it.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vlmsearch.config import Preset, VLMConfig
from vlmsearch.errors import ConfigError
from vlmsearch.registry import Registry
from vlmsearch.vlm.base import (
    AttributeQuery,
    Backend,
    BackendError,
    Usage,
    VLMResponse,
    check_attributes,
    check_interface,
)
from vlmsearch.vlm.errors import MalformedAnswerError
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.interfaces.base import ElicitationInterface

__all__ = [
    "build_vlm",
    "preset_backend",
]


@dataclass(frozen=True)
class QueryResult:
    """What one query produced.

    `distributions` maps attribute name -> q over its values (None when the answer
    was malformed, then `error` says why); `raw` holds every answer text in order;
    `latency_s` sums the backends' reported latencies (kept from the original call
    when replayed from the cache), `wall_s` is this call's own time; `cached` is
    True when every response came from the cache; `retries` and `wait_s` sum the
    responses' extra HTTP attempts and seconds waited on rate limits and backoff.
    """

    distributions: dict[str, np.ndarray] | None
    raw: tuple[str, ...]
    error: MalformedAnswerError | None
    usage: Usage
    latency_s: float
    n_requests: int
    cached: bool
    interface: str = ""
    wall_s: float = 0.0
    responses: tuple[VLMResponse, ...] = field(default=(), repr=False, compare=False)
    retries: int = 0
    wait_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def _valid(q: np.ndarray) -> bool:
    return bool(
        q.ndim == 1 and np.all(np.isfinite(q)) and np.all(q >= 0) and abs(q.sum() - 1) < 1e-6
    )


def query_vlm(
    backend: Backend,
    interface: str | ElicitationInterface,
    image: np.ndarray,
    attributes: Sequence[AttributeQuery],
    *,
    seed: int,
) -> QueryResult:
    """Ask `backend` about `attributes` of `image` through `interface` (a name or an instance).

    A backend that cannot answer the interface at all (`vlm.base.check_interface`: the
    embedded VLM without an answer writer for it) or cannot perceive one of the attributes
    (`vlm.base.check_attributes`: the embedded VLM and a family it does not read) raises
    `CapabilityError` before any request.
    """
    t0 = time.perf_counter()
    itf = get_interface(interface)
    check_interface(backend, itf.name)
    attrs = tuple(attributes)
    check_attributes(backend, attrs)
    requests = itf.build_requests(image, attrs, seed, capabilities=backend.capabilities)
    responses = tuple(backend.complete(r) for r in requests)
    raw = tuple(c.text for r in responses for c in r.choices)
    usage = Usage()
    for r in responses:
        usage = usage + r.usage
    dists: dict[str, np.ndarray] | None
    error: MalformedAnswerError | None = None
    try:
        dists = itf.parse_answers(requests, responses, attrs)
    except MalformedAnswerError as exc:
        dists, error = None, exc
    if dists is not None:
        bad = [name for name, q in dists.items() if not _valid(q)]
        if bad:  # a parser contract violation is a bug, not a bad answer
            raise AssertionError(f"{itf.name} produced an invalid distribution for {bad}")
    return QueryResult(
        distributions=dists,
        raw=raw,
        error=error,
        usage=usage,
        latency_s=float(sum(r.latency_s for r in responses)),
        n_requests=len(requests),
        cached=bool(responses) and all(r.cached for r in responses),
        interface=itf.name,
        wall_s=time.perf_counter() - t0,
        responses=responses,
        retries=int(sum(r.retries for r in responses)),
        wait_s=float(sum(r.wait_s for r in responses)),
    )


#: Backend name -> factory(model=None, base_url=None, **options) returning a `Backend`.
#: ``openai`` takes `OpenAIBackend`'s options; its `capabilities` may also be the text of
#: ``--capabilities`` (`vlm.base.parse_capabilities`: no-n, no-logprobs, no-json-schema).
BACKENDS: Registry[Callable[..., Backend]] = Registry("backend", "vlmsearch.backends")


@BACKENDS.register("embedded")
def _embedded(
    model: str | None = None,
    base_url: str | None = None,
    *,
    vlm: VLMConfig | None = None,
    **kw: Any,
) -> Backend:
    """The embedded VLM; `vlm` gives its profile and the constants set on top of it."""
    from vlmsearch.vlm.embedded.model import EmbeddedVLM

    if base_url is not None:
        raise ConfigError("the embedded backend runs in-process; --base-url is for openai")
    if vlm is not None:
        kw = {"profile": vlm.profile, "overrides": vlm.overrides(), **kw}
    if model:
        kw["model"] = model
    return EmbeddedVLM(**kw)


@BACKENDS.register("embedded-ideal")
def _embedded_ideal(
    model: str | None = None,
    base_url: str | None = None,
    *,
    vlm: VLMConfig | None = None,
    **kw: Any,
) -> Backend:
    """The embedded VLM's ideal profile, whatever `vlm.profile` says, plus its overrides."""
    if vlm is not None:
        kw = {"overrides": vlm.overrides(), **kw}
    return _embedded(model, base_url, **{**kw, "profile": "ideal"})


@BACKENDS.register("openai")
def _openai(model: str | None = None, base_url: str | None = None, **kw: Any) -> Backend:
    try:
        from vlmsearch.vlm.client.openai_backend import OpenAIBackend
    except ImportError as exc:
        raise BackendError(
            f"the OpenAI-compatible backend is unavailable ({exc}); "
            "install it with: pip install 'vlmsearch[openai]'"
        ) from None
    caps = kw.get("capabilities")
    if isinstance(caps, str):
        # a ``--capabilities no-n,no-logprobs`` text: what the server lacks
        from vlmsearch.vlm.base import parse_capabilities
        from vlmsearch.vlm.client.openai_backend import OPENAI_CAPABILITIES

        kw["capabilities"] = parse_capabilities(caps, OPENAI_CAPABILITIES)
    backend: Backend = OpenAIBackend(model=model or "gpt-4o-mini", base_url=base_url, **kw)
    return backend


def build_vlm(preset: Preset, **options: Any) -> Backend:
    """The VLM a preset runs: its `backend` section with its `vlm` section.

    The one constructor behind the library's default (`run_episode` without a backend), the
    studies (`study.backends.build_backend`) and every command, so one preset is one VLM
    (same kind, model, server, capabilities, constants and model name) whichever of them
    runs it. `options` go to the backend's factory (a remote backend's rate limits).
    """
    b = preset.backend
    if b.capabilities is not None:
        options = {"capabilities": b.capabilities, **options}
    return make_backend(b.kind, b.model, b.base_url, vlm=preset.vlm, **options)


def preset_backend(
    vlm: VLMConfig | None,
    kind: str = "embedded",
    *,
    model: str | None = None,
    base_url: str | None = None,
    **options: Any,
) -> Backend:
    """`build_vlm` of a preset with this `vlm` section and backend (`vlm` None: the
    profile's own constants); kept for callers that hold the sections, not a preset."""
    from vlmsearch.config import BackendConfig

    caps = options.pop("capabilities", None)
    if caps is not None and not isinstance(caps, str):  # a parsed `Capabilities`
        options["capabilities"] = caps
        caps = None
    backend = BackendConfig(kind, model, base_url, caps)
    return build_vlm(Preset("backend", vlm=vlm or VLMConfig(), backend=backend), **options)


def _takes_vlm(factory: Callable[..., Backend]) -> bool:
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False
    p = params.get("vlm")
    return p is not None and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)


def make_backend(
    name: str,
    model: str | None = None,
    base_url: str | None = None,
    *,
    vlm: VLMConfig | None = None,
    **options: Any,
) -> Backend:
    """Build a backend by name; the OpenAI one reads its API key from the environment.

    `vlm` (a preset's `vlm` section) goes to factories that declare a `vlm` parameter: the
    embedded ones (``embedded`` uses `vlm.profile`, ``embedded-ideal`` the ideal profile,
    both with `vlm.overrides()` on top; constants that differ from the profile's give a
    model name of their own, `EmbeddedVLM`); others, `openai` among them, ignore it.
    An unknown name raises `ConfigError` listing the known ones.
    """
    factory = BACKENDS[name]
    if vlm is not None and _takes_vlm(factory):
        options = {**options, "vlm": vlm}
    return factory(model=model, base_url=base_url, **options)
