"""What a model costs: list prices and image prompt tokens, looked up by model-name prefix.

Dated snapshots share their family's entry ("gpt-4o-mini-2024-07-18" → "gpt-4o-mini"): the
longest matching prefix wins. Backends declare their pricing (`Capabilities.pricing`); these
tables are the defaults for OpenAI models and the study's pre-flight token estimate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

__all__ = [
    "DEFAULT_IMAGE_TOKENS",
    "DEFAULT_PRICES",
    "IMAGE_PROMPT_TOKENS",
    "by_model_prefix",
    "image_prompt_tokens",
]

V = TypeVar("V")


@dataclass(frozen=True)
class Pricing:
    """USD per one million input (prompt) and output (completion) tokens."""

    input_per_1m: float
    output_per_1m: float

    def cost(self, prompt_tokens: int, completion_tokens: int) -> float:
        return (prompt_tokens * self.input_per_1m + completion_tokens * self.output_per_1m) / 1e6


# Standard (non-batch) list prices from https://openai.com/api/pricing as of
# 2024-08 (gpt-4o-mini since its 2024-07-18 launch, gpt-4o since
# gpt-4o-2024-08-06). Prices change: pass price_per_1m_input/output to override.
# Image inputs are billed as prompt tokens, which the API's usage already counts.
DEFAULT_PRICES: dict[str, Pricing] = {
    "gpt-4o-mini": Pricing(0.15, 0.60),
    "gpt-4o": Pricing(2.50, 10.00),
}

#: Prompt tokens one image costs, by model prefix (OpenAI bills gpt-4o-mini images at 33x the
#: gpt-4o rate: 2833 tokens for a low-detail image); other models: 85.
IMAGE_PROMPT_TOKENS: dict[str, int] = {"gpt-4o-mini": 2833, "gpt-4o": 85}
DEFAULT_IMAGE_TOKENS = 85


def by_model_prefix(table: Mapping[str, V], model: str) -> V | None:
    """The entry of `model` in `table` by longest matching name prefix, or None."""
    matches = [name for name in table if model == name or model.startswith(name + "-")]
    return table[max(matches, key=len)] if matches else None


def price_for(model: str) -> Pricing | None:
    """List price of `model` (dated snapshots share it), or None for an unpriced model."""
    return by_model_prefix(DEFAULT_PRICES, model)


def image_prompt_tokens(model: str) -> int:
    """Prompt tokens one low-detail image costs on `model` (`DEFAULT_IMAGE_TOKENS` if unknown)."""
    n = by_model_prefix(IMAGE_PROMPT_TOKENS, model)
    return DEFAULT_IMAGE_TOKENS if n is None else n
