"""The search-and-identify study (paper §V-B): conditions x paired seeds, resumable.

Trial i of every condition uses environment seed `seed + i`, so all
conditions see the same environments and — as far as their paths allow — the
same per-query blur draws (the episode derives each draw from the seed, the
candidate and its query count). Each finished trial is appended durably to
`trials.jsonl`; tables and the figure are rebuilt atomically from it, so a
run killed at any point (even SIGKILL) and restarted with the same arguments
resumes without losing or duplicating a trial.

`trials.csv` holds only what the seeds determine, so it is byte-identical
for the same arguments whichever executor (or machine) ran it; the wall-clock
planning times, which measure the machine, go to `timing.csv` (same keys).

Per-trial failure classes (as VLFM reports them):
`correct` (converged on the target), `declared_distractor` (converged on a
wrong candidate), `timeout_target_seen` (T_max reached after the target was
discovered), `timeout_target_unseen` (T_max reached without ever seeing it).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch import __version__
from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.concurrency import ClientLimits, backend_options, process_share, query_pool
from vlmsearch.study.conditions import Condition
from vlmsearch.study.executors import make_executor
from vlmsearch.study.pending import PendingTrials
from vlmsearch.study.preflight import check_runs
from vlmsearch.study.search_summary import (
    FAILURE_CLASSES,
    paired_tests,
    summarize,
    survival_table,
)
from vlmsearch.study.store import (
    TrialLog,
    atomic_write,
    check_or_write_config,
    have_pyarrow,
    normalise_preset,
    study_lock,
)

__all__ = [
    "FAILURE_CLASSES",
    "SEED_MAX",
    "TIMING_FIELDS",
    "TRIAL_FIELDS",
    "BackendSpec",
    "SearchStudyResult",
    "TrialTask",
    "check_seeds",
    "failure_class",
    "run_search_study",
    "run_trial",
    "run_trial_tasks",
    "summarize",
]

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


def failure_class(converged: bool, correct: bool, target_seen: bool) -> str:
    if converged:
        return "correct" if correct else "declared_distractor"
    return "timeout_target_seen" if target_seen else "timeout_target_unseen"


_OBS_MODELS: dict[str, Any] = {}


def _observation_model(data: dict[str, Any] | None) -> Any:
    """The model for `data`, parsed once per process (keyed by a digest of the whole dict)."""
    if data is None:
        return None
    import hashlib
    import json

    key = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    if key not in _OBS_MODELS:
        from vlmsearch.belief.observation_model import SemanticObservationModel

        _OBS_MODELS[key] = SemanticObservationModel.from_dict(data)
    return _OBS_MODELS[key]


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Run one episode and return its trial record (module-level: picklable for workers)."""
    from vlmsearch.episode import run_episode

    t0 = time.perf_counter()
    preset = Preset.from_dict(task.preset)
    record_trace = task.trace_dir is not None
    res = run_episode(
        preset,
        task.condition.planner,
        task.condition.params_dict(),
        task.seed,
        backend=build_backend(task.backend.for_preset(preset), task.client),
        interface=task.interface,
        observation_model=_observation_model(task.observation_model),
        record_trace=record_trace,
        query_pool=query_pool(task.client.concurrency),
    )
    if record_trace and task.trace_dir:
        from vlmsearch.episode import write_trace

        write_trace(res, Path(task.trace_dir) / f"{task.condition.key}_trial{task.trial:03d}.jsonl")
    converged, correct = bool(res.converged), bool(res.correct)
    target_seen = bool(getattr(res, "target_seen", False))
    return {
        "condition": task.condition.key,
        "trial": task.trial,
        "seed": task.seed,
        "converged": converged,
        "correct": correct,
        "failure_class": failure_class(converged, correct, target_seen),
        "steps": int(res.steps),
        "candidates_discovered": int(res.candidates_discovered),
        "target_seen": target_seen,
        "vlm_queries": int(res.vlm_queries),
        "failed_queries": int(res.failed_queries),
        "declared_id": res.declared_id,
        "target_id": int(res.target_id),
        "plan_ms_median": float(res.plan_ms_median),
        "plan_ms_max": float(res.plan_ms_max),
        "plan_ms_total": float(getattr(res, "plan_ms_total", 0.0)),
        "wall_s": time.perf_counter() - t0,
        "vlm_requests": int(res.vlm_requests),
        "prompt_tokens": int(res.prompt_tokens),
        "completion_tokens": int(res.completion_tokens),
        "vlm_retries": int(res.vlm_retries),
        "vlm_wait_s": float(res.vlm_wait_s),
    }


@dataclass
class SearchStudyResult:
    out_dir: Path
    trials: pd.DataFrame
    summary: pd.DataFrame
    resumed: bool
    n_new: int
    wall_s: float


def _write_tables(
    out: Path, log: TrialLog, conditions: Sequence[Condition], t_max: int
) -> tuple[pd.DataFrame, pd.DataFrame]:
    order = {c.key: i for i, c in enumerate(conditions)}
    full = pd.DataFrame(log.records(), columns=list(dict.fromkeys(TRIAL_FIELDS + TIMING_FIELDS)))
    if len(full):
        full = full.sort_values(
            ["condition", "trial"], key=lambda s: s.map(order) if s.name == "condition" else s
        ).reset_index(drop=True)
    df = full[list(TRIAL_FIELDS)]
    timing = full[list(TIMING_FIELDS)]
    atomic_write(out / "trials.csv", lambda p: df.to_csv(p, index=False))
    atomic_write(out / "timing.csv", lambda p: timing.to_csv(p, index=False))
    if have_pyarrow("the trials go to trials.csv only, without trials.parquet"):
        atomic_write(out / "trials.parquet", lambda p: df.to_parquet(p, index=False))
    summary = summarize(full, conditions, t_max)
    atomic_write(out / "summary.csv", lambda p: summary.to_csv(p, index=False))
    survival = survival_table(full, conditions, t_max)
    atomic_write(out / "survival.csv", lambda p: survival.to_csv(p, index=False))
    tests = paired_tests(full, conditions, t_max)
    atomic_write(out / "paired_tests.csv", lambda p: tests.to_csv(p, index=False))
    return full, summary


def _normalise_config(old: dict[str, Any]) -> dict[str, Any]:
    """A stored config.json as this version writes it (for the resume comparison).

    A folder written before `Preset.vlm` existed lacks the preset's ``vlm`` section and the
    backend's ``vlm`` field: both take the defaults they ran with, so it still resumes.
    """
    new = normalise_preset(old)
    spec, stored = new.get("backend"), new.get("preset")
    if isinstance(spec, dict) and "vlm" not in spec and isinstance(stored, dict):
        spec = {**spec, "vlm": stored.get("vlm")}
    if isinstance(spec, dict) and "capabilities" not in spec:  # before --capabilities
        spec = {**spec, "capabilities": None}
    return {**new, "backend": spec} if isinstance(spec, dict) else new


#: Largest trial seed: the seed columns of trials.parquet are int64.
SEED_MAX = 2**63 - 1


def check_single_robot(preset: Preset) -> None:
    """A ConfigError for a team preset: these studies run one robot (teams: `team-study`)."""
    if preset.team.robots != 1:
        raise ConfigError(
            f"team.robots={preset.team.robots}: this study runs one robot; "
            "use `vlmsearch team-study` for teams"
        )


def check_seeds(seed: int, n_trials: int) -> None:
    """`ConfigError` unless trial seeds ``seed .. seed + n_trials - 1`` are in [0, `SEED_MAX`]."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"the seed must be a non-negative integer, got {seed!r}")
    if int(seed) + max(int(n_trials), 1) - 1 > SEED_MAX:
        raise ConfigError(f"seed {seed} + {n_trials} trials exceeds the largest seed {SEED_MAX}")


def run_trial_tasks(
    ex: Any,
    tasks: Sequence[Any],
    log: TrialLog,
    desc: str,
    progress: bool,
    flush: Callable[[], object],
    record: Callable[[int, dict[str, Any]], dict[str, Any]] = lambda _i, r: r,
) -> int:
    """Run `tasks` on `ex`, append each finished record to `log`; `flush` every 10 s."""
    bar = None
    if progress and tasks:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc=desc, unit="trial", dynamic_ncols=True)
    n_new = 0
    last_flush = time.monotonic()
    try:
        for idx, rec in ex.run(run_trial, tasks):
            log.append(record(idx, rec))
            n_new += 1
            if bar is not None:
                bar.update(1)
            if time.monotonic() - last_flush > 10.0:  # keep the tables fresh on long runs
                flush()
                last_flush = time.monotonic()
    finally:
        if bar is not None:
            bar.close()
    return n_new


def _client_share(limits: ClientLimits, executor: str, workers: int | None) -> ClientLimits:
    """Each worker process's share of the rate limits (threads share one limiter)."""
    threads_only = limits.concurrency > 1 and (workers or 1) <= 1
    if not limits.limited or threads_only or executor == "serial":
        return limits
    if executor == "ray" and workers is None:
        raise ConfigError("--rpm/--tpm with --executor ray need --workers (each gets a share)")
    import os

    return process_share(limits, workers or os.cpu_count() or 1)


def run_search_study(
    preset: Preset,
    conditions: Sequence[Condition],
    out_dir: Path,
    *,
    trials: int | None = None,
    seed: int = 0,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    calibration: dict[str, Any] | None = None,
    calibration_path: str | None = None,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    save_traces: bool = False,
    progress: bool = True,
    plot: bool = True,
    concurrency: int = 1,
    rpm: float | None = None,
    tpm: float | None = None,
) -> SearchStudyResult:
    """Run (or resume) the study and write trials.csv, summary.csv, config.json, outcomes.png.

    `calibration` is a fitted observation model as a dict (`SemanticObservationModel.to_dict`),
    or None for the documented default model. The backend takes the preset's `vlm`
    section (`BackendSpec.for_preset`); config.json records the whole preset, and a
    resume with any other preset is refused. `concurrency` episodes run in threads of this
    process (remote VLMs) and `rpm`/`tpm` limit what is sent (`study.concurrency`); neither
    changes a result, so neither is part of the study's identity.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    n_trials = trials if trials is not None else preset.trials
    check_seeds(seed, n_trials)
    check_single_robot(preset)
    # every argument is checked before the folder is touched: a bad executor must not
    # leave a config.json that makes the next run claim it resumed
    ex = make_executor(executor, workers=workers, address=address, concurrency=concurrency)
    client = _client_share(ClientLimits(concurrency, rpm, tpm), executor, workers)
    backend = (backend or BackendSpec()).for_preset(preset)
    backend_options(backend.backend_kind, backend.capabilities, client)
    interface = interface or preset.search.interface
    check_runs([preset], conditions, seed=seed, interface=interface, observation_model=calibration)
    config = {
        "study": "search",
        "preset": preset.to_dict(),
        "conditions": [dataclasses.asdict(c) for c in conditions],
        "trials": n_trials,
        "seed": seed,
        "interface": interface,
        "backend": backend.to_dict(),
        "calibration_path": calibration_path,
        "calibration": calibration,
        "package_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    with study_lock(out):
        resumed = check_or_write_config(
            out,
            config,
            key_fields=(
                "study",
                "preset",
                "conditions",
                "trials",
                "seed",
                "interface",
                "backend",
                "calibration",
            ),
            normalise=_normalise_config,
        )
        log = TrialLog(out / "trials.jsonl", ("condition", "trial"), required=TRIAL_FIELDS)
        trace_dir = str(out / "traces") if save_traces else None
        templates = [
            TrialTask(
                preset=preset.to_dict(),
                condition=c,  # each pending task gets its own condition, trial and seed
                trial=0,
                seed=seed,
                interface=interface,
                backend=backend,
                observation_model=calibration,
                trace_dir=trace_dir,
                client=client,
            )
            for c in conditions[:1]
        ]
        done = ((0, r["condition"], r["trial"]) for r in log.records())
        tasks = PendingTrials(templates, conditions, n_trials, seed, done)  # built lazily

        def flush() -> None:
            _write_tables(out, log, conditions, preset.search.t_max)

        n_new = run_trial_tasks(ex, tasks, log, "search study", progress, flush)
        df, summary = _write_tables(out, log, conditions, preset.search.t_max)
        if plot and len(df):
            from vlmsearch.study.search_plots import plot_beta_trend, plot_search_outcomes

            t_max = preset.search.t_max
            survival = survival_table(df, conditions, t_max)
            plot_search_outcomes(summary, survival, out / "outcomes.png", t_max=t_max)
            if summary["beta_share"].notna().sum() >= 2:
                plot_beta_trend(summary, out / "beta_trend.png", t_max=t_max)
    return SearchStudyResult(out, df, summary, resumed, n_new, time.perf_counter() - t0)
