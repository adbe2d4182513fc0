"""What an interface study will send before it runs: queries, requests, tokens and cost.

`plan_study` counts the interfaces' own requests and measures their text tokens on one
sample view; the image tokens and prices are looked up in `vlmsearch.vlm.pricing`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from vlmsearch.study.targets import TargetSet
from vlmsearch.vlm.base import Backend, attribute_queries
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.interfaces.base import ElicitationInterface
from vlmsearch.vlm.pricing import image_prompt_tokens

__all__ = [
    "StudyPlan",
    "plan_study",
]


@dataclass(frozen=True)
class StudyPlan:
    """What a study will send: queries, requests and (for priced backends) an estimated cost."""

    n_queries: int
    n_requests: int
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float | None
    per_interface: Mapping[str, int] = field(default_factory=dict)

    def describe(self) -> str:
        cost = "unknown" if self.cost_usd is None else f"~${self.cost_usd:.2f}"
        return (
            f"{self.n_queries} queries ({self.n_requests} requests, "
            f"~{self.prompt_tokens / 1e6:.2f}M prompt + ~{self.completion_tokens / 1e6:.2f}M "
            f"completion tokens), estimated cost {cost}"
        )


def plan_study(
    backend: Backend,
    interfaces: Sequence[str | ElicitationInterface],
    targets: Mapping[str, TargetSet],
) -> StudyPlan:
    """Count queries/requests and estimate tokens and cost before a study runs.

    Requests are the interfaces' own (`build_requests` for the backend's capabilities).
    Tokens are measured, not guessed: the embedded VLM answers each interface's request for
    one sample view in the format asked, and its answer length (4 characters per token) and
    the prompt length give the text tokens; each image adds `IMAGE_PROMPT_TOKENS`. The cost
    comes from the backend's `estimate_cost` when it has one (the OpenAI backend does).
    """
    from vlmsearch.vlm.embedded import IMAGE_TOKENS
    from vlmsearch.vlm.embedded.model import EmbeddedVLM

    itfs = [get_interface(i) for i in interfaces]
    sets = list(targets.values())
    n_targets = sum(len(t) for t in sets)
    if not sets or n_targets == 0:
        return StudyPlan(0, 0, 0, 0, 0.0, {})
    sample = sets[0][0]
    attrs = attribute_queries(sets[0].vocabulary)
    ref = EmbeddedVLM()
    img_tokens = image_prompt_tokens(str(getattr(backend, "model", "")))
    n_requests = prompt = completion = 0
    per_if: dict[str, int] = {}
    for itf in itfs:
        itf.check(backend.capabilities)
        reqs = itf.build_requests(sample.image, attrs, 0, capabilities=backend.capabilities)
        p = c = 0
        for r in reqs:
            u = ref.complete(r).usage
            p += u.prompt_tokens - IMAGE_TOKENS + img_tokens
            c += u.completion_tokens
        per_if[itf.name] = len(reqs) * n_targets
        n_requests += len(reqs) * n_targets
        prompt += p * n_targets
        completion += c * n_targets
    estimate = getattr(backend, "estimate_cost", None)
    cost: float | None = 0.0
    if callable(estimate):
        cost = estimate(1, prompt, completion)
    elif getattr(backend, "name", "") != "embedded":
        cost = None
    return StudyPlan(n_targets * len(itfs), n_requests, prompt, completion, cost, per_if)
