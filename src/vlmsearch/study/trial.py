"""One trial of any study: a task (preset, condition, seed, VLM) in, one record out.

`run_trial` is the only place a study runs an episode, whatever the study (search, sweep,
team, ...) and whatever executor runs it; it is module-level so worker processes can
pickle it. A record holds the columns of `TRIAL_FIELDS` (what the seed determines), of
`TIMING_FIELDS` (what measures the machine and the VLM service) and of `TEAM_FIELDS`
(the team's accounting; one robot is a team of one).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlmsearch.config import Preset
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.concurrency import ClientLimits, query_pool
from vlmsearch.study.conditions import Condition

__all__ = [
    "FAILURE_CLASSES",
    "TEAM_FIELDS",
    "TIMING_FIELDS",
    "TRIAL_FIELDS",
    "TrialTask",
    "failure_class",
    "run_trial",
]

FAILURE_CLASSES = ("correct", "declared_distractor", "timeout_target_seen", "timeout_target_unseen")

TRIAL_FIELDS = (
    "condition",
    "trial",
    "seed",
    "converged",
    "correct",
    "failure_class",
    "steps",
    "candidates_discovered",
    "target_seen",
    "vlm_queries",
    "failed_queries",
    "declared_id",
    "target_id",
)

#: Measurements of this machine and of the VLM service (wall clock, tokens the backend
#: reported), kept out of trials.csv so that file is identical for the same seeds whatever
#: executor or machine ran it.
TIMING_FIELDS = (
    "condition",
    "trial",
    "plan_ms_median",
    "plan_ms_max",
    "plan_ms_total",
    "wall_s",
    "vlm_requests",
    "prompt_tokens",
    "completion_tokens",
    "vlm_retries",
    "vlm_wait_s",
)

#: A team's accounting: K, its sharing and planning modes, robot-steps (K · steps),
#: queries about a candidate another robot had ruled out, and the robot that declared.
TEAM_FIELDS = (
    "robots",
    "sharing",
    "planning",
    "robot_steps",
    "redundant_queries",
    "declared_by",
)


@dataclass(frozen=True)
class TrialTask:
    preset: dict[str, Any]
    condition: Condition
    trial: int
    seed: int
    interface: str
    backend: BackendSpec
    observation_model: dict[str, Any] | None = None
    trace_dir: str | None = None
    client: ClientLimits = dataclasses.field(default_factory=ClientLimits)
    #: Also record, per step, the posterior's max π and whether declaring its argmax would
    #: be right (``max_pi``, ``top_correct``: the stop rule's calibration episodes).
    trajectory: bool = False


def failure_class(converged: bool, correct: bool, target_seen: bool) -> str:
    if converged:
        return "correct" if correct else "declared_distractor"
    return "timeout_target_seen" if target_seen else "timeout_target_unseen"


_OBS_MODELS: dict[str, Any] = {}


def observation_model(data: dict[str, Any] | None) -> Any:
    """The model for `data`, parsed once per process (keyed by a digest of the whole dict)."""
    if data is None:
        return None
    key = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    if key not in _OBS_MODELS:
        from vlmsearch.belief.observation_model import SemanticObservationModel

        _OBS_MODELS[key] = SemanticObservationModel.from_dict(data)
    return _OBS_MODELS[key]


def _episode(preset: Preset, task: TrialTask, record_trace: bool) -> Any:
    """The episode of `task`: the one episode loop, for one robot or a team of K."""
    from vlmsearch.episode import run_episode

    return run_episode(
        preset,
        task.condition.planner,
        task.condition.params_dict(),
        task.seed,
        backend=build_backend(task.backend.for_preset(preset), task.client),
        interface=task.interface,
        observation_model=observation_model(task.observation_model),
        record_trace=record_trace,
        query_pool=query_pool(task.client.concurrency),
    )


def _write_trace(res: Any, task: TrialTask) -> None:
    path = Path(str(task.trace_dir)) / f"{task.condition.key}_trial{task.trial:03d}.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    from vlmsearch.episode import write_trace  # one versioned trace, one robot or a team

    write_trace(res, path)


def _trajectory(res: Any) -> dict[str, list[Any]]:
    """Per step of a traced episode: max π, and whether declaring its argmax is right."""
    assert res.trace is not None and res.header is not None
    truth = res.header.scenario or {}
    target = next(
        (int(c["x"]), int(c["y"])) for c in truth["candidates"] if c["id"] == res.target_id
    )
    pis, oks = [], []
    for step in res.trace:
        top = step.posterior.top()
        pis.append(0.0 if top is None else float(top[1]))
        oks.append(top is not None and top[0] == target)
    return {"max_pi": pis, "top_correct": oks}


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Run one episode and return its trial record (module-level: picklable for workers)."""
    t0 = time.perf_counter()
    preset = Preset.from_dict(task.preset)
    record_trace = task.trace_dir is not None or task.trajectory
    res = _episode(preset, task, record_trace)
    if task.trace_dir is not None:
        _write_trace(res, task)
    converged, correct = bool(res.converged), bool(res.correct)
    target_seen = bool(getattr(res, "target_seen", False))
    steps = int(res.steps)
    declared_by = getattr(res, "declared_by", 0 if converged else None)
    extra = _trajectory(res) if task.trajectory else {}
    return extra | {
        "condition": task.condition.key,
        "trial": task.trial,
        "seed": task.seed,
        "converged": converged,
        "correct": correct,
        "failure_class": failure_class(converged, correct, target_seen),
        "steps": steps,
        "candidates_discovered": int(res.candidates_discovered),
        "target_seen": target_seen,
        "vlm_queries": int(res.vlm_queries),
        "failed_queries": int(res.failed_queries),
        "declared_id": res.declared_id,
        "target_id": int(res.target_id),
        "robots": int(preset.team.robots),
        "sharing": preset.team.sharing,
        "planning": preset.team.planning,
        "robot_steps": int(getattr(res, "robot_steps", steps)),
        "redundant_queries": int(getattr(res, "redundant_queries", 0)),
        "declared_by": None if declared_by is None else int(declared_by),
        "plan_ms_median": float(res.plan_ms_median),
        "plan_ms_max": float(res.plan_ms_max),
        "plan_ms_total": float(getattr(res, "plan_ms_total", 0.0)),
        "wall_s": time.perf_counter() - t0,
        "vlm_requests": int(getattr(res, "vlm_requests", 0)),
        "prompt_tokens": int(getattr(res, "prompt_tokens", 0)),
        "completion_tokens": int(getattr(res, "completion_tokens", 0)),
        "vlm_retries": int(getattr(res, "vlm_retries", 0)),
        "vlm_wait_s": float(getattr(res, "vlm_wait_s", 0.0)),
    }
