"""How studies build their VLM: a picklable `BackendSpec`, built once per process.

What the VLM is (kind, model, server, capabilities, the embedded VLM's constants) is the
preset's (`Preset.backend`, `Preset.vlm`); a spec adds where answers come from (a response
cache, replay) and may override the preset's backend fields. `build_backend` is the
studies' and the commands' way to the backend; underneath it is `vlm.query.build_vlm`, the
same constructor the library's default uses, so a preset runs one VLM whichever entry
point runs it. (Re-exported by `study.search_study`.)
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Any

from vlmsearch.config import BackendConfig, Preset, VLMConfig
from vlmsearch.study.concurrency import ClientLimits, backend_options

__all__ = ["BackendSpec", "build_backend"]


@dataclass(frozen=True)
class BackendSpec:
    """How a worker process builds its VLM backend (picklable; no secrets inside).

    `kind`, `model`, `base_url` and `capabilities` are those of the preset's `backend`
    section (`config.BackendConfig`) once `for_preset` has run; set here (not None) they
    override it. `vlm` is the preset's `vlm` section as a dict (`VLMConfig`: the embedded
    VLM's profile and failure constants; real VLMs ignore it), None for the backend's own
    defaults. `capabilities` (what a remote server lacks: no-n, no-logprobs,
    no-json-schema) changes the requests, so it is part of the study's identity; the cache
    and replay are not.
    """

    kind: str | None = None  # None: the preset's (embedded by default)
    model: str | None = None
    base_url: str | None = None
    cache_path: str | None = None
    replay: bool = False
    vlm: dict[str, Any] | None = None
    capabilities: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The spec as plain data, `kind` resolved (an unset kind is the default embedded
        VLM, as config.json has always recorded it)."""
        return {**dataclasses.asdict(self), "kind": self.backend_kind}

    def for_preset(self, preset: Preset) -> BackendSpec:
        """This spec with `preset`'s `vlm` section and, where not set here, its `backend`
        section (kind, model, base URL, capabilities)."""
        b = preset.backend
        return dataclasses.replace(
            self,
            kind=self.kind or b.kind,
            model=self.model if self.model is not None else b.model,
            base_url=self.base_url if self.base_url is not None else b.base_url,
            capabilities=self.capabilities if self.capabilities is not None else b.capabilities,
            vlm=dataclasses.asdict(preset.vlm),
        )

    @property
    def backend_kind(self) -> str:
        """The backend's registry name (`kind`, or the default ``embedded`` when unset)."""
        return self.kind or BackendConfig().kind

    def preset(self) -> Preset:
        """A preset whose `backend` and `vlm` sections are this spec's (`vlm.query.build_vlm`)."""
        vlm = VLMConfig() if self.vlm is None else VLMConfig(**self.vlm)
        # capabilities go to the factory as an option (`backend_options`, which also
        # refuses them for an in-process backend with the flag's name)
        backend = BackendConfig(self.backend_kind, self.model, self.base_url, None)
        return Preset("backend", vlm=vlm, backend=backend)

    def identity(self) -> dict[str, Any]:
        """What decides this VLM's answers: what a result computed with it is valid for.

        The backend kind, model, server and capabilities, the `vlm` section, and for the
        embedded VLMs the model name they declare (it carries a digest of every constant
        that differs from the profile's: ``embedded-pixel-v2+c30aaa8a``). Not the response
        cache or replay, which change where answers come from, not what they are.
        """
        declared = self.model
        if self.backend_kind.startswith("embedded"):  # local and cheap (built once per process)
            plain = dataclasses.replace(self, cache_path=None, replay=False)
            declared = getattr(build_backend(plain), "model", None)
        return {
            "kind": self.backend_kind,
            "model": self.model,
            "base_url": self.base_url,
            "capabilities": self.capabilities,
            "vlm": self.vlm,
            "declared_model": declared,
        }


#: Built backends by spec (as sorted JSON: the `vlm` dict makes a spec unhashable).
_BACKENDS: dict[str, Any] = {}
_BACKENDS_LOCK = threading.Lock()


def build_backend(spec: BackendSpec, limits: ClientLimits | None = None) -> Any:
    """The backend for `spec`, built once per process (the embedded VLM precomputes prototypes).

    `spec.kind` is a name of the VLM backend registry (`vlmsearch.vlm.query.BACKENDS`:
    embedded, embedded-ideal, openai); the OpenAI backend reads its key from the worker's
    environment. `limits` gives a remote backend this process's rate limits.
    """
    import json

    opts = backend_options(spec.backend_kind, spec.capabilities, limits)
    key = json.dumps([spec.to_dict(), opts], sort_keys=True)
    with _BACKENDS_LOCK:  # concurrent episodes share one backend (and its limiter)
        return _BACKENDS[key] if key in _BACKENDS else _build(spec, opts, key)


def _build(spec: BackendSpec, opts: dict[str, Any], key: str) -> Any:
    if key not in _BACKENDS:
        from vlmsearch.vlm.query import build_vlm

        backend: Any = None if spec.replay else build_vlm(spec.preset(), **opts)
        if spec.cache_path:
            from vlmsearch.vlm.cache import CachedBackend, ResponseCache

            backend = CachedBackend(backend, ResponseCache(spec.cache_path), replay=spec.replay)
        _BACKENDS[key] = backend
    return _BACKENDS[key]
