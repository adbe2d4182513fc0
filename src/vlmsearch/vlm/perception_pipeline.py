"""The agent's camera-to-evidence pipeline (`Perception`) and one VLM answer
(`SemanticObservation`), used by `vlmsearch.agent` (which re-exports both).

`Perception` turns a camera image into per-attribute distributions with the agent's own VLM
backend and elicitation interface, counts requests, tokens, retries and rate-limit waits,
and sends the queries of one step concurrently when given a pool.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vlmsearch.util import CPU_GATE
from vlmsearch.world.grid import Cell

__all__ = ["Perception", "SemanticObservation"]


@dataclass(frozen=True)
class SemanticObservation:
    """One VLM answer about the object seen at `cell`, taken from robot cell `position`."""

    cell: Cell
    position: Cell
    distributions: Mapping[str, np.ndarray] | None
    quality: float
    error: str | None = None
    raw: str = ""


@dataclass
class Perception:
    """The agent's camera-to-evidence pipeline: VLM backend, elicitation interface, quality.

    `query(image, seed)` returns (distributions or None, error text or None, raw answer);
    `query_many` asks about several images, concurrently on `pool` (a
    `concurrent.futures.Executor`) when one is set, with the answers in the order asked;
    `quality(image)` is the sharpness score the reliability weights are binned on.
    """

    backend: Any
    interface: Any
    attributes: tuple[Any, ...]
    #: Token and request accounting over the episode (as reported by the backend).
    requests: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    #: HTTP attempts beyond the first, and seconds waited on rate limits and backoff.
    retries: int = 0
    wait_s: float = 0.0
    #: Where the queries of one step go concurrently (None: one after another).
    pool: Any = None

    def ask(self, image: np.ndarray, seed: int) -> Any:
        """The backend's `QueryResult` for `image` (no bookkeeping: safe in any thread)."""
        from vlmsearch.vlm.query import query_vlm

        return query_vlm(self.backend, self.interface, image, self.attributes, seed=seed)

    def account(self, res: Any) -> tuple[dict[str, np.ndarray] | None, str | None, str]:
        """Count `res` in the episode's usage and return what `query` returns."""
        self.requests += int(res.n_requests)
        self.prompt_tokens += int(res.usage.prompt_tokens)
        self.completion_tokens += int(res.usage.completion_tokens)
        self.retries += int(getattr(res, "retries", 0))
        self.wait_s += float(getattr(res, "wait_s", 0.0))
        err = getattr(res, "error", None)
        raw = getattr(res, "raw", "") or ""
        if err is not None or res.distributions is None:
            return None, str(err) if err is not None else "no distributions", str(raw)
        return {k: np.asarray(v, dtype=np.float64) for k, v in res.distributions.items()}, None, ""

    def query(
        self, image: np.ndarray, seed: int
    ) -> tuple[dict[str, np.ndarray] | None, str | None, str]:
        with CPU_GATE.released():  # a network wait: other episodes may compute meanwhile
            res = self.ask(image, seed)
        return self.account(res)

    def query_many(
        self, items: list[tuple[np.ndarray, int]]
    ) -> list[tuple[dict[str, np.ndarray] | None, str | None, str]]:
        """`query` of each (image, seed), sent concurrently on `pool` if set; in order."""
        if self.pool is None or len(items) < 2:
            return [self.query(image, seed) for image, seed in items]
        futures = [self.pool.submit(self.ask, image, seed) for image, seed in items]
        with CPU_GATE.released():  # a network wait: other episodes may compute meanwhile
            results = [f.result() for f in futures]
        return [self.account(r) for r in results]

    @staticmethod
    def quality(image: np.ndarray) -> float:
        from vlmsearch.vlm.quality import image_quality

        return float(image_quality(image))
