"""Writing the embedded VLM's chat answer: the generic helpers every answer writer uses.

An interface's answer writer (`writers.AnswerWriter`) writes through an `AnswerContext`,
which holds the request's sampling parameters, its random generator and the answer quirks'
constants, and knows the generic parts: the decoder's sharpened distribution,
draws at the request's temperature, 5 % rounding of verbal confidences, JSON choices and
letter tokens with `top_logprobs`. Also here: the refusal text, the `max_tokens` cut and the
usage estimate.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vlmsearch.vlm.base import Choice, SamplingParams, TokenLogprob, Usage, VLMRequest
from vlmsearch.vlm.embedded.config import PerceptionConfig
from vlmsearch.vlm.embedded.perception import tempered

__all__ = [
    "draw",
    "limit_tokens",
    "request_rng",
    "step_round",
    "usage_estimate",
]

#: Prompt tokens counted for the image in the usage estimate.
IMAGE_TOKENS = 85
#: The answer to a request the reader cannot understand.
REFUSAL_TEXT = (
    "I'm sorry, but I can't tell what you would like me to report about this image. "
    "Please list the attributes with their possible values and the answer format."
)
#: Non-label tokens padding `top_logprobs` beyond the K labels, as real models show.
FILLER_TOKENS = (
    "The", "Option", "**", "I", "Answer", "\n", "It", "This", "Letter", "(",
    "Based", "In", "From", "Looking", "My", "Correct", "Choice", "Object", "Here", "So",
)  # fmt: skip
FILLER_LOGPROB = math.log(1e-7)


def request_rng(request: VLMRequest) -> np.random.Generator:
    """The generator of a request's sampling draws, seeded by a SHA-256 digest of all of it.

    The image's shape, dtype and bytes go into the stream (not a digest of them) followed by
    the prompt, system prompt, JSON schema and sampling parameters: these bytes seed every
    sampled answer, so they must not change.
    """
    h = hashlib.sha256()
    img = np.ascontiguousarray(request.image)
    h.update(repr((img.shape, str(img.dtype))).encode())
    h.update(img.tobytes())
    s = request.sampling
    for part in (
        request.prompt,
        request.system_prompt,
        json.dumps(request.json_schema, sort_keys=True, default=str),
        repr((s.n, s.temperature, s.logprobs, s.top_logprobs, s.max_tokens, s.seed)),
    ):
        h.update(b"\x00")
        h.update(part.encode("utf-8"))
    return np.random.default_rng(np.frombuffer(h.digest(), dtype=np.uint32))


def draw(p: np.ndarray, temperature: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """Indices drawn from p^(1/T) (argmax when T is 0)."""
    if temperature <= 1e-6:
        return np.full(size, int(np.argmax(p)))
    return rng.choice(len(p), size=size, p=tempered(p, temperature))


def step_round(x: float, step: float) -> float:
    """x rounded to a multiple of `step`, then to 2 decimals."""
    return round(round(x / step) * step, 2)


@dataclass(frozen=True)
class AnswerContext:
    """What an interface's answer writer needs besides the readings.

    `sampling` is the request's, `rng` the request's generator (`request_rng`; writers draw
    from it in a fixed order), `config` the model's constants (`decoder_temperature`,
    `verbal_step`, `verbal_top1_floor`).
    """

    sampling: SamplingParams
    rng: np.random.Generator
    config: PerceptionConfig

    @property
    def n(self) -> int:
        """How many choices to write."""
        return self.sampling.n

    def decoded(self, r: np.ndarray) -> np.ndarray:
        """The generated tokens' distribution r_dec = softmax(log r / decoder_temperature)."""
        return tempered(r, self.config.decoder_temperature)

    def sample(self, p: np.ndarray) -> np.ndarray:
        """n indices drawn from p^(1/T) at the request's temperature (argmax at T = 0)."""
        return draw(p, self.sampling.temperature, self.rng, self.n)

    def verbal(self, x: float) -> float:
        """A verbal probability: x rounded to `verbal_step` (5 %) steps."""
        return step_round(x, self.config.verbal_step)

    def json_choices(self, answer: Any) -> list[Choice]:
        """n identical choices, each the JSON text of `answer`."""
        text = json.dumps(answer)
        return [Choice(text) for _ in range(self.n)]

    def letter_choices(self, labels: Sequence[str], r: np.ndarray) -> list[Choice]:
        """n single-token letter answers with the request's `top_logprobs` alternatives.

        The letter of argmax r_dec (T = 0) or a draw from r_dec^(1/T); the alternatives are
        the K labels and non-label `FILLER_TOKENS` at `FILLER_LOGPROB` each, ranked by
        log-probability (at most 20), so a label less likely than a filler drops out of a
        short top list.
        """
        s = self.sampling
        dec = self.decoded(r)
        n_fill = max(0, min(s.top_logprobs, 20) - len(labels))
        fillers = FILLER_TOKENS[:n_fill]
        dec = dec * (1.0 - len(fillers) * math.exp(FILLER_LOGPROB))
        log_dec = np.log(np.maximum(dec, 1e-300))
        ranked = [(labels[i], float(log_dec[i])) for i in range(len(labels))]
        ranked += [(t, FILLER_LOGPROB) for t in fillers]
        ranked.sort(key=lambda t: -t[1])  # stable: labels before fillers on ties
        top = tuple(ranked[: max(0, min(s.top_logprobs, 20))])
        picks = draw(dec, s.temperature, self.rng, s.n)
        out = []
        for i in picks:
            token = labels[int(i)]
            lps = (TokenLogprob(token, float(log_dec[int(i)]), top),) if s.logprobs else None
            out.append(Choice(token, lps))
        return out


def limit_tokens(choice: Choice, max_tokens: int) -> Choice:
    """`choice` cut to `max_tokens` (4 characters a token), finish_reason "length" if cut."""
    limit = 4 * max_tokens
    if len(choice.text) <= limit:
        return choice
    return Choice(choice.text[:limit], choice.logprobs, finish_reason="length")


def usage_estimate(request: VLMRequest, choices: Sequence[Choice]) -> Usage:
    """Token counts estimated at 4 characters a token plus `IMAGE_TOKENS` for the image."""
    prompt_tokens = (len(request.system_prompt) + len(request.prompt) + 3) // 4 + IMAGE_TOKENS
    completion = sum(max(1, (len(c.text) + 3) // 4) for c in choices)
    return Usage(prompt_tokens, completion)
