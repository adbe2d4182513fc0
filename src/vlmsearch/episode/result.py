"""An episode's outcome (`EpisodeResult`, one type for a lone robot and a team) and its trace.

Only here, on the evaluation side, is the declared cell mapped to a true candidate id.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

from vlmsearch.belief.observation_model import SemanticObservationModel, default_observation_model
from vlmsearch.config import BackendConfig, Preset, VLMConfig
from vlmsearch.errors import ConfigError
from vlmsearch.records import StepRecord, Trace, TraceHeader
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.simulator import Task

__all__: list[str] = []


@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one episode. `declared_id`/`target_id` are world ids (evaluation only).

    A team (``robots`` = K > 1) reports the same accounting as a lone robot, summed over
    the team: `steps` are team steps (every robot moves once per step), `robot_steps` =
    K · steps; `vlm_queries`, `failed_queries` and the VLM usage (requests, tokens,
    retries, wait) count every belief's; `plan_ms_*` time each team step's planning (all
    robots); `robot_queries` are the queries each robot's views sent; `redundant_queries`
    counts queries about a candidate another robot's belief had already ruled out (π < 0.01;
    always 0 under full sharing: one belief); `declared_by` is the robot whose belief
    declared (a lone robot: 0 once converged, at T_max too).

    With ``record_trace``, `trace` holds the typed step records and `header` the trace
    header (configuration, task, ground truth); `trace_records` gives the file's JSON.
    """

    converged: bool
    correct: bool
    steps: int
    declared_id: int | None
    target_id: int
    candidates_discovered: int
    target_seen: bool
    vlm_queries: int
    failed_queries: int
    plan_ms_median: float
    plan_ms_max: float
    plan_ms_total: float
    vlm_requests: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    vlm_retries: int = 0
    vlm_wait_s: float = 0.0
    declared_cell: tuple[int, int] | None = None
    declared_probability: float = 0.0
    seed: int = 0
    planner: str = ""
    planner_params: dict[str, Any] = field(default_factory=dict)
    preset: str = ""
    interface: str = ""
    trace: tuple[StepRecord, ...] | None = None
    header: TraceHeader | None = None
    robots: int = 1
    sharing: str = "full"
    planning: str = "coordinated"
    robot_steps: int = 0
    declared_by: int | None = None
    redundant_queries: int = 0
    robot_queries: tuple[int, ...] = ()

    def to_dict(self, *, include_trace: bool = False) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k not in ("header", "trace")}
        d["declared_cell"] = None if self.declared_cell is None else list(self.declared_cell)
        d["robot_queries"] = list(self.robot_queries)
        if include_trace:
            d["trace"] = None if self.trace is None else [s.to_dict() for s in self.trace]
        return d


@lru_cache(maxsize=8)
def default_backend(vlm: VLMConfig, backend: BackendConfig | None = None) -> Any:
    """The VLM a preset with these `vlm` and `backend` sections runs when no backend is given.

    `vlm.query.build_vlm`, as the studies and the command line build it, so
    `run_episode(preset, seed=S)` and `vlmsearch episode --preset ... --seed S` run one
    VLM. Built once per pair of sections (the embedded VLM precomputes prototypes).
    """
    from vlmsearch.vlm.query import build_vlm

    return build_vlm(Preset("backend", vlm=vlm, backend=backend or BackendConfig()))


@lru_cache(maxsize=8)
def default_model(vocabulary_name: str) -> SemanticObservationModel:
    """`default_observation_model` of a vocabulary (built once per name)."""
    return default_observation_model(get_vocabulary(vocabulary_name), 0)


def task_entry(task: Task) -> dict[str, Any]:
    """The trace header's ``task``: what the agent was told."""
    d = task.description
    entry = {
        "shape": [int(task.shape[0]), int(task.shape[1])],
        "start": [int(task.start[0]), int(task.start[1])],
        # attribute -> value; a weighted description: its acceptable values joined by "|"
        "description": d.as_dict()
        if d.is_crisp
        else {a: "|".join(w) for a, w in d.weights().items()},
        "description_text": d.text(),
        "vocabulary": task.vocabulary.to_dict(),
        "n_total": int(task.n_total),
    }
    if not d.is_crisp:
        entry["description_weights"] = d.weights()
    return entry


def episode_trace(result: EpisodeResult) -> Trace:
    """The typed `Trace` of an episode run with ``record_trace=True`` (result in the header)."""
    if result.trace is None or result.header is None:
        raise ConfigError("this episode was run without record_trace=True")
    return Trace(replace(result.header, result=result.to_dict()), result.trace)


def trace_records(result: EpisodeResult) -> list[dict[str, Any]]:
    """The trace as JSON objects: a header (config, task, scenario, result), one per step."""
    return episode_trace(result).records()


def write_trace(result: EpisodeResult, path: Path | str) -> Path:
    """Write a replay file: JSON Lines, a header (config, scenario, result), one line per step."""
    return episode_trace(result).write(path)
