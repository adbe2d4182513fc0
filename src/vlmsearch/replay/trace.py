"""Episode traces for the replay viewer: a `Replay` over the typed trace records.

A `Replay` is a validated trace (`vlmsearch.records.Trace`): the header (configuration,
what the agent was told, the ground truth for post-hoc display, the result) and one
`StepRecord` per step. Version-1 traces (before the occupancy map and image digests were
recorded) load too; the viewer then says what it cannot show.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.errors import VlmsearchError
from vlmsearch.records import (
    StepRecord,
    Trace,
    TraceError,
    TraceHeader,
    decode_occupancy,
    read_trace,
)
from vlmsearch.replay.episode_checks import check_header, check_steps
from vlmsearch.world.attributes import get_vocabulary, parse_description
from vlmsearch.world.floorplan import FloorPlan

__all__: list[str] = []


class ReplayError(VlmsearchError):
    """A replay cannot be produced (bad output path, missing optional package)."""


@dataclass(frozen=True)
class Replay:
    """A validated episode trace. `steps[t]` is the state after t moves."""

    header: TraceHeader
    steps: tuple[StepRecord, ...]
    source: str = "<episode>"

    def __post_init__(self) -> None:
        # the one validator of this format: every consumer (the HTML viewer, the GIF/MP4,
        # the query images) reads a `Replay`, and a trace is untrusted input
        try:
            check_header(self.header)
            families = self.vocabulary
            _ = self.description  # a version-1 trace parses its description text here
        except VlmsearchError as exc:
            raise TraceError(f"{self.source}: line 1: {exc}") from None
        try:
            check_steps(self.steps, families, self.floor_plan)
        except TraceError as exc:
            raise TraceError(f"{self.source}: {exc}") from None

    # -- what the agent was told --------------------------------------------------------------

    @property
    def version(self) -> int:
        return self.header.version

    @property
    def preset(self) -> dict[str, Any]:
        return dict(self.header.preset)

    @property
    def shape(self) -> tuple[int, int]:
        return self.header.shape

    @property
    def floor_plan(self) -> FloorPlan | None:
        """The map the episode ran on (from the header's ``map``); None: the open grid."""
        return self.header.floor_plan

    @property
    def eta(self) -> float:
        return float(self.preset.get("search", {}).get("eta", 0.95))

    @property
    def sensor_radius(self) -> int:
        return int(self.preset.get("sensor", {}).get("radius", 1))

    @property
    def n_total(self) -> int:
        task = self.header.task
        if task:
            return int(task["n_total"])
        return int(self.preset.get("world", {}).get("n_candidates", 0))

    @property
    def planner_params(self) -> dict[str, Any]:
        return dict(self.header.planner_params)

    @property
    def vocabulary(self) -> dict[str, list[str]]:
        """Attribute -> ordered values (the layout of every distribution in the trace)."""
        task = self.header.task
        if task:
            return {k: list(v) for k, v in task["vocabulary"]["families"].items()}
        name = self.preset.get("world", {}).get("vocabulary", "paper")
        return {f.name: list(f.values) for f in get_vocabulary(name)}

    @property
    def description(self) -> dict[str, str]:
        """The target description the agent was given (attribute -> value)."""
        task = self.header.task
        if task:
            return dict(task["description"])
        name = self.preset.get("world", {}).get("vocabulary", "paper")
        text = str((self.header.scenario or {}).get("description", ""))
        if not text:
            return {}
        d = parse_description(text, get_vocabulary(name))
        return {a: "|".join(w) for a, w in d.weights().items()}

    @property
    def description_text(self) -> str:
        task = self.header.task
        if task and task.get("description_text"):
            return str(task["description_text"])
        return str((self.header.scenario or {}).get("description", ""))

    # -- post hoc ----------------------------------------------------------------------------

    @property
    def result(self) -> dict[str, Any]:
        return dict(self.header.result or {})

    @property
    def ground_truth(self) -> dict[str, Any] | None:
        """The scenario (true candidates and target): for post-hoc display only."""
        truth = self.header.scenario
        return dict(truth) if truth else None

    # -- per step ----------------------------------------------------------------------------

    def occupancy(self, t: int) -> np.ndarray | None:
        """Occupancy belief after step t as an (H, W) float array (row y, column x)."""
        enc = self.steps[t].occupancy
        return None if enc is None else decode_occupancy(enc, self.shape)

    def max_pi(self, t: int) -> float:
        return self.steps[t].posterior.max_pi

    def confident_step(self) -> int | None:
        """The first step at which max π ≥ η (eq. 18), or None."""
        for t in range(len(self.steps)):
            if self.max_pi(t) >= self.eta:
                return t
        return None


def replay_from_records(records: Iterable[Any], source: str = "<episode>") -> Replay:
    """Validate trace records (header first, then steps 0..T) into a `Replay`."""
    trace = Trace.from_records(records, source)
    return Replay(header=trace.header, steps=trace.steps, source=source)


def load_trace(path: Path | str) -> Replay:
    """Read and validate a trace file; any problem raises one-line `TraceError`."""
    trace = read_trace(path)
    return Replay(header=trace.header, steps=trace.steps, source=str(path))


def replay_from_result(result: Any) -> Replay:
    """A `Replay` straight from an `EpisodeResult` run with ``record_trace=True``."""
    from vlmsearch.episode import trace_records

    # a JSON round trip gives exactly what a trace file would hold
    records = json.loads(json.dumps(trace_records(result)))
    return replay_from_records(records, f"episode seed {result.seed}")
