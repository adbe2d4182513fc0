"""OpenAI-compatible chat-completions backend (GPT-4o-mini, vLLM, Ollama, LM Studio, llama.cpp).

One `OpenAIBackend` speaks the chat-completions protocol through the `openai`
package; `base_url` picks the server. This module is the transport: client, its own
retry loop with backoff, a thread-safe token/cost meter (`vlm.client.usage`) and a
pre-flight cost estimate; the request and response conversion is `vlm.client.openai_wire`,
prices `vlm.pricing` (re-exported here). The API key is read from the environment
only and never stored on the backend, logged, or put in an error.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import time
import weakref
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from vlmsearch.vlm.base import (
    BackendError,
    Capabilities,
    CapabilityError,
    Choice,
    Usage,
    VLMRequest,
    VLMResponse,
)
from vlmsearch.vlm.client.openai_wire import (  # the base URL rules live with the wire format
    OPENAI_API_BASE,
    cause,
    chat_params,
    convert_completion,
    is_openai_api,
    one_line,
    resolve_base_url,
    retry_after,
    should_retry,
    status_message,
)
from vlmsearch.vlm.client.ratelimit import RateLimiter, shared_limiter
from vlmsearch.vlm.client.usage import UsageMeter
from vlmsearch.vlm.pricing import Pricing, price_for

if TYPE_CHECKING:  # pragma: no cover - typing only
    from openai import OpenAI

__all__ = [
    "MAX_RETRY_AFTER_S",
    "NO_KEY_PLACEHOLDER",
    "OPENAI_CAPABILITIES",
    "OpenAIBackend",
]

# Kept importable from here (older code and tests): the wire helpers' former private names.
_retry_after = retry_after
_convert = convert_completion

#: Sent as the bearer token to a `base_url` server when OPENAI_API_KEY is unset:
#: local servers (vLLM, Ollama, our `vlmsearch vlm serve`) ignore it, but the client
#: refuses to run without one.
NO_KEY_PLACEHOLDER = "not-needed"

#: What api.openai.com's vision chat models (gpt-4o, gpt-4o-mini) support.
OPENAI_CAPABILITIES = Capabilities(logprobs=True, max_top_logprobs=20, n=True, json_schema=True)

#: Status codes worth another attempt: request timeout, rate limit, server errors.
_RETRY_STATUS = frozenset({408, 429})
#: Longest single sleep of our own exponential backoff (seconds).
_MAX_BACKOFF_S = 30.0
#: Default longest Retry-After we wait out (seconds); a server asking for more fails at once.
MAX_RETRY_AFTER_S = 300.0


#: Every live backend of this process, so a forked worker can give each a fresh client.
_LIVE: weakref.WeakSet[OpenAIBackend] = weakref.WeakSet()


def _renew_after_fork() -> None:
    for backend in list(_LIVE):
        backend._after_fork()


if hasattr(os, "register_at_fork"):
    # registered after vlm.client.ratelimit's own handler (imported above), so limiters are fresh
    os.register_at_fork(after_in_child=_renew_after_fork)


def _import_openai() -> Any:
    try:
        import openai
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BackendError(
            "the OpenAI backend needs the 'openai' package: pip install 'vlmsearch[openai]'"
        ) from exc
    return openai


class OpenAIBackend:
    """A chat-completions VLM reached through the `openai` client.

    Parameters
    ----------
    model:
        Model name as the server knows it ("gpt-4o-mini", "Qwen/Qwen2-VL-7B-Instruct", "llava").
    base_url:
        An OpenAI-compatible server's `/v1` URL; None: $OPENAI_BASE_URL if set (as the
        openai client reads it), else api.openai.com (`resolve_base_url`). The API key
        goes to that server, whichever it is.
    timeout:
        Seconds per HTTP attempt.
    max_retries:
        Extra attempts after the first on 408/429/5xx, timeouts and connection
        errors, with exponential backoff `backoff_base * 2**k` (capped at 30 s)
        times a jitter factor in [0.5, 1]. Other 4xx fail at once. A server's
        ``x-should-retry: true/false`` overrides that choice, and its Retry-After
        (``retry-after-ms``, or ``retry-after`` in seconds or as an HTTP date) is
        waited out exactly, never shortened.
    max_retry_after:
        Longest Retry-After (seconds) worth waiting; a server asking for longer fails
        the request at once with a `BackendError` saying how long it asked for.
    capabilities:
        What the server supports. Default: `OPENAI_CAPABILITIES` (logprobs with
        top 20, n, strict JSON schema), right for api.openai.com and vLLM. Other
        servers differ: Ollama ignores `n` and older versions lack logprobs, so use
        e.g. `Capabilities(json_schema=True)` there (interfaces then draw samples
        by repeated calls).
    price_per_1m_input, price_per_1m_output:
        USD per million tokens; default: `capabilities.pricing` if given, else
        `DEFAULT_PRICES` for known OpenAI models, none (cost not tracked) for other
        models. The price in force is declared as `self.capabilities.pricing`.
    image_detail:
        Optional `image_url.detail` ("low", "high", "auto"); None leaves the
        server default. "low" is the cheapest on api.openai.com and loses nothing
        on our 64-pixel views.

    api_key_env:
        The environment variable holding the API key (default OPENAI_API_KEY).
        The key is sent to `base_url`, whatever it is: for a server of your own
        that wants a key, use e.g. `api_key_env="VLLM_API_KEY"` so your OpenAI key
        stays home.

    rpm, tpm:
        Requests and tokens per minute this process may send (`vlm.client.ratelimit`): every
        HTTP attempt takes its turn in the process's one shared limiter for (rpm, tpm),
        so all backends and concurrent episodes of a process share the allowance. None:
        unlimited. A retry after a Retry-After waits that long, then its turn.

    The key is read from the environment at construction (and again in a
    worker process after unpickling) and handed to the client only: it is not
    an attribute of the backend, in its repr, its errors or the meter. Without
    a key, a `base_url` server is sent `NO_KEY_PLACEHOLDER`; api.openai.com
    raises `BackendError`.
    """

    name = "openai"

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        timeout: float = 60.0,
        max_retries: int = 4,
        backoff_base: float = 0.5,
        capabilities: Capabilities | None = None,
        price_per_1m_input: float | None = None,
        price_per_1m_output: float | None = None,
        *,
        image_detail: str | None = None,
        api_key_env: str = "OPENAI_API_KEY",
        max_retry_after: float = MAX_RETRY_AFTER_S,
        rpm: float | None = None,
        tpm: float | None = None,
    ) -> None:
        if not model:
            raise BackendError("model name must not be empty")
        if not (timeout > 0 and math.isfinite(timeout)):
            raise BackendError(f"timeout must be a positive number of seconds, got {timeout!r}")
        if max_retries < 0:
            raise BackendError(f"max_retries must be >= 0, got {max_retries!r}")
        if not (backoff_base >= 0 and math.isfinite(backoff_base)):
            raise BackendError(f"backoff_base must be >= 0, got {backoff_base!r}")
        if not (max_retry_after >= 0 and math.isfinite(max_retry_after)):
            raise BackendError(f"max_retry_after must be >= 0 s, got {max_retry_after!r}")
        if image_detail not in (None, "auto", "low", "high"):
            raise BackendError(f"image_detail must be auto, low or high, got {image_detail!r}")
        self.model = model
        self.base_url = resolve_base_url(base_url)
        self.rpm, self.tpm = rpm, tpm
        self._limiter: RateLimiter | None = shared_limiter(rpm, tpm)
        self.timeout = float(timeout)
        self.max_retries = int(max_retries)
        self.backoff_base = float(backoff_base)
        self.max_retry_after = float(max_retry_after)
        caps = capabilities if capabilities is not None else OPENAI_CAPABILITIES
        self.image_detail = image_detail
        self.api_key_env = api_key_env
        pricing = caps.pricing if caps.pricing is not None else price_for(model)
        if price_per_1m_input is not None or price_per_1m_output is not None:
            base = pricing or Pricing(0.0, 0.0)
            pricing = Pricing(
                base.input_per_1m if price_per_1m_input is None else float(price_per_1m_input),
                base.output_per_1m if price_per_1m_output is None else float(price_per_1m_output),
            )
        #: What the server supports, with the price this backend meters (None: unpriced).
        self.capabilities = replace(caps, pricing=pricing)
        self.meter = UsageMeter(pricing)
        # Jitter only spreads retries in time; it never touches results, so an
        # unseeded private generator is right here (not the study's RNG).
        self._jitter = random.Random()
        self._client = self._make_client()
        _LIVE.add(self)

    # -- client -------------------------------------------------------------------------

    def _make_client(self) -> OpenAI:
        openai = _import_openai()
        key = os.environ.get(self.api_key_env) or None
        if key is None:
            if is_openai_api(self.base_url):
                raise BackendError(
                    f"{self.api_key_env} is not set; export it to use api.openai.com "
                    "(or pass base_url for a local server)"
                )
            key = NO_KEY_PLACEHOLDER
        # max_retries=0: the client's own retries would be invisible to us; our loop
        # counts every attempt in the meter, controls the backoff and always ends
        # in one BackendError.
        return openai.OpenAI(
            api_key=key,
            base_url=self.base_url or OPENAI_API_BASE,
            timeout=self.timeout,
            max_retries=0,
        )

    def close(self) -> None:
        self._client.close()

    # Worker processes get a copy without the client (which holds the key); the
    # copy builds its own from the worker's environment.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_client"]
        del state["_limiter"]  # each process draws from its own shared limiter
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._limiter = shared_limiter(self.rpm, self.tpm)
        self._client = self._make_client()
        _LIVE.add(self)

    def _after_fork(self) -> None:
        """In a forked worker: a client of its own (the parent's open connections must
        not be shared by two processes) and this process's limiter."""
        self._limiter = shared_limiter(self.rpm, self.tpm)
        with contextlib.suppress(BackendError):
            self._client = self._make_client()

    def __repr__(self) -> str:
        where = self.base_url or "api.openai.com"
        return f"OpenAIBackend(model={self.model!r}, base_url={where!r})"

    __str__ = __repr__

    # -- accounting ---------------------------------------------------------------------

    @property
    def pricing(self) -> Pricing | None:
        return self.meter.pricing

    def estimate_cost(
        self, n_requests: int, prompt_tokens_each: int, completion_tokens_each: int
    ) -> float | None:
        """Pre-flight USD estimate of `n_requests` calls of the given size (None if unpriced).

        Count sampled answers in `completion_tokens_each` (n samples cost n
        completions); count an image as the prompt tokens the provider bills
        for it (gpt-4o-mini: 2 833 tokens for a low-detail image).
        """
        if min(n_requests, prompt_tokens_each, completion_tokens_each) < 0:
            raise BackendError("estimate_cost takes nonnegative counts")
        if self.pricing is None:
            return None
        return n_requests * self.pricing.cost(prompt_tokens_each, completion_tokens_each)

    # -- the protocol -------------------------------------------------------------------

    def complete(self, request: VLMRequest) -> VLMResponse:
        """Send one chat-completions request (with retries) and convert the answer.

        A refusal (`message.refusal`) becomes a `Choice` whose text is the refusal
        and whose finish_reason is "refusal", so the interface parser raises
        RefusalError; `content_filter` and `length` finish reasons pass through.
        Without the `n` capability, n > 1 is served by n calls (seed + i).
        """
        sp = request.sampling
        caps = self.capabilities
        if sp.logprobs and not caps.logprobs:
            raise CapabilityError(f"{self.model} at {self._where()} does not return logprobs")
        if sp.top_logprobs > caps.max_top_logprobs and sp.logprobs:
            raise CapabilityError(
                f"{self.model} returns at most {caps.max_top_logprobs} top_logprobs, "
                f"{sp.top_logprobs} asked"
            )
        if sp.n < 1:
            raise BackendError(f"n must be >= 1, got {sp.n}")
        start = time.perf_counter()
        retries, waited = [0], [0.0]  # this call's extra attempts and seconds spent waiting
        if sp.n == 1 or caps.n:
            choices, usage, model = self._call(
                request, n=sp.n, seed=sp.seed, tally=(retries, waited)
            )
        else:
            choices, usage, model = [], Usage(), self.model
            for i in range(sp.n):
                seed = None if sp.seed is None else sp.seed + i
                c, u, model = self._call(request, n=1, seed=seed, tally=(retries, waited))
                choices += c
                usage = usage + u
        return VLMResponse(
            choices=tuple(choices),
            model=model,
            usage=usage,
            latency_s=time.perf_counter() - start,
            retries=retries[0],
            wait_s=waited[0],
        )

    def _where(self) -> str:
        return self.base_url or "api.openai.com"

    def build_params(self, request: VLMRequest, *, n: int, seed: int | None) -> dict[str, Any]:
        """The keyword arguments of `chat.completions.create` for `request` (no secrets)."""
        return chat_params(
            request,
            model=self.model,
            n=n,
            seed=seed,
            image_detail=self.image_detail,
            json_schema=self.capabilities.json_schema,
            # api.openai.com deprecates max_tokens (newer models reject it); most local
            # servers only know max_tokens.
            max_tokens_key="max_completion_tokens"
            if is_openai_api(self.base_url)
            else "max_tokens",
        )

    def complete_json(
        self,
        messages: list[dict[str, Any]],
        schema_name: str,
        schema: dict[str, Any],
        *,
        max_tokens: int = 800,
    ) -> str:
        """One text-only chat completion with JSON-schema output (retries as `complete`).

        For requests without an image (the LLM description parser, the family proposal,
        whose longer answers ask for more `max_tokens`): returns the first choice's text,
        or raises `BackendError`.
        """
        params: dict[str, Any] = {"model": self.model, "messages": messages, "temperature": 0.0}
        params["max_completion_tokens" if is_openai_api(self.base_url) else "max_tokens"] = (
            max_tokens
        )
        if self.capabilities.json_schema:
            params["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": schema_name, "schema": schema, "strict": True},
            }
        choices, _, _ = self._send(params)
        if not choices:
            raise BackendError(f"{self._where()} sent no choice")
        return choices[0].text

    def _call(
        self,
        request: VLMRequest,
        *,
        n: int,
        seed: int | None,
        tally: tuple[list[int], list[float]] | None = None,
    ) -> tuple[list[Choice], Usage, str]:
        """One request built from `request` (see `_send`)."""
        return self._send(self.build_params(request, n=n, seed=seed), tally=tally)

    def _send(
        self, params: dict[str, Any], *, tally: tuple[list[int], list[float]] | None = None
    ) -> tuple[list[Choice], Usage, str]:
        """One request with its retries; `tally` adds (retries, seconds waited) to its lists.

        Sent with the client's documented `post` (its errors, auth and parsing; our own
        retries): `chat.completions.create` would re-walk every parameter against its
        typed schema first, ~9 ms of CPU per request with an image in it, which is most of
        what a process spends per request at high concurrency. The body is plain JSON
        (`build_params`), so that walk changes nothing in it.
        """
        openai = _import_openai()
        attempts = self.max_retries + 1
        retries, waited = tally if tally is not None else ([0], [0.0])
        for attempt in range(attempts):
            if attempt > 0:
                retries[0] += 1
            if self._limiter is not None:
                waited[0] += self._limiter.acquire()
            self.meter.record_attempt()
            wait_s: float | None = None
            problem = ""
            try:
                completion = self._client.post(
                    "/chat/completions", body=params, cast_to=openai.types.chat.ChatCompletion
                )
            except openai.APITimeoutError:
                problem = f"timed out after {self.timeout:g} s"
            except openai.APIConnectionError as exc:
                problem = f"connection error ({cause(exc)})"
            except openai.APIStatusError as exc:
                status = exc.status_code
                problem = f"HTTP {status}: {status_message(exc)}"
                verdict = should_retry(exc)  # the server's word beats our status table
                retryable = status in _RETRY_STATUS or status >= 500
                if not (retryable if verdict is None else verdict):
                    self.meter.record_failure()
                    raise BackendError(self._scrub(f"{self._where()} refused: {problem}")) from None
                wait_s = retry_after(exc)
                if status == 429 and wait_s is not None and self._limiter is not None:
                    self._limiter.hold(wait_s)  # the process's other requests wait it out too
                if wait_s is not None and wait_s > self.max_retry_after and attempt + 1 < attempts:
                    self.meter.record_failure()
                    raise BackendError(
                        self._scrub(
                            f"{self._where()} asks to retry after {wait_s:.0f} s, longer than "
                            f"max_retry_after={self.max_retry_after:g} s: {problem}"
                        )
                    ) from None
            except openai.OpenAIError as exc:
                self.meter.record_failure()
                raise BackendError(
                    self._scrub(f"{self._where()}: {type(exc).__name__}: {one_line(str(exc))}")
                ) from None
            else:
                try:
                    result = convert_completion(completion, self.model)
                except Exception as exc:  # a server answered 200 with the wrong shape
                    self.meter.record_failure()
                    raise BackendError(
                        f"{self._where()} sent an unreadable completion ({type(exc).__name__})"
                    ) from None
                self.meter.record(result[1])
                if self._limiter is not None:
                    self._limiter.charge(result[1].prompt_tokens + result[1].completion_tokens)
                return result
            if attempt + 1 < attempts:
                pause = self._backoff(attempt, wait_s)
                waited[0] += pause
                self._sleep(pause)
        self.meter.record_failure()
        raise BackendError(
            self._scrub(f"{self._where()} failed after {attempts} attempt(s): {problem}")
        )

    @staticmethod
    def _sleep(seconds: float) -> None:
        """Wait before a retry (a method so tests can record the waits)."""
        time.sleep(seconds)

    def _backoff(self, attempt: int, retry_after: float | None) -> float:
        """Seconds before the next attempt: the server's Retry-After as given (the caller
        has refused one above `max_retry_after`), else jittered exponential backoff."""
        if retry_after is not None and retry_after >= 0:
            return retry_after
        delay = min(self.backoff_base * 2.0**attempt, _MAX_BACKOFF_S)
        return delay * (0.5 + 0.5 * self._jitter.random())

    def _scrub(self, message: str) -> str:
        """Remove the API key from a message, whatever a server echoed back."""
        key = os.environ.get(self.api_key_env)
        message = one_line(message)
        if key and len(key) >= 4:
            message = message.replace(key, "<redacted>")
        return message[:500]
