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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.conditions import Condition
from vlmsearch.study.engine import StudySpec, run_study
from vlmsearch.study.search_summary import paired_tests, summarize, survival_table
from vlmsearch.study.store import atomic_write, have_pyarrow, normalise_preset
from vlmsearch.study.trial import TIMING_FIELDS, TRIAL_FIELDS

__all__ = [
    "BackendSpec",
    "SearchStudyResult",
    "build_backend",
    "plot_tables",
    "run_search_study",
    "search_spec",
    "write_tables",
]


@dataclass
class SearchStudyResult:
    out_dir: Path
    trials: pd.DataFrame
    summary: pd.DataFrame
    resumed: bool
    n_new: int
    wall_s: float


def write_tables(
    out: Path, records: list[dict[str, Any]], conditions: Sequence[Condition], t_max: int
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """trials.csv (+ .parquet), timing.csv, summary.csv, survival.csv and paired_tests.csv
    from the records (in condition, trial order); the full trial frame and the summary."""
    full = pd.DataFrame(records, columns=list(dict.fromkeys(TRIAL_FIELDS + TIMING_FIELDS)))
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


def plot_tables(
    out: Path, df: pd.DataFrame, summary: pd.DataFrame, conditions: Sequence[Condition], t_max: int
) -> None:
    """outcomes.png (and beta_trend.png with two EIG weightings or more) from the tables."""
    if not len(df):
        return
    from vlmsearch.study.search_plots import plot_beta_trend, plot_search_outcomes

    survival = survival_table(df, conditions, t_max)
    plot_search_outcomes(summary, survival, out / "outcomes.png", t_max=t_max)
    if summary["beta_share"].notna().sum() >= 2:
        plot_beta_trend(summary, out / "beta_trend.png", t_max=t_max)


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
    spec = search_spec(preset, conditions, trials=trials, seed=seed, interface=interface,
                       backend=backend, calibration=calibration,
                       calibration_path=calibration_path)  # fmt: skip
    t_max = preset.search.t_max

    def tables(out: Path, records: list[dict[str, Any]]) -> tuple[pd.DataFrame, pd.DataFrame]:
        return write_tables(out, records, conditions, t_max)

    run = run_study(spec, out_dir, tables, executor=executor, workers=workers, address=address,
                    concurrency=concurrency, rpm=rpm, tpm=tpm, save_traces=save_traces,
                    progress=progress, desc="search study")  # fmt: skip
    df, summary = run.tables
    if plot:
        plot_tables(run.out_dir, df, summary, conditions, t_max)
    return SearchStudyResult(run.out_dir, df, summary, run.resumed, run.n_new, run.wall_s)


def search_spec(
    preset: Preset,
    conditions: Sequence[Condition],
    *,
    trials: int | None = None,
    seed: int = 0,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    calibration: dict[str, Any] | None = None,
    calibration_path: str | None = None,
) -> StudySpec:
    """The search study as data: conditions x paired seeds on one preset, no axes."""
    backend = (backend or BackendSpec()).for_preset(preset)
    record = {
        "conditions": [dataclasses.asdict(c) for c in conditions],
        "trials": trials if trials is not None else preset.trials,
        "seed": seed,
        "interface": interface or preset.search.interface,
        "backend": backend.to_dict(),
        "calibration_path": calibration_path,
        "calibration": calibration,
    }
    return StudySpec(
        kind="search",
        preset=preset,
        conditions=tuple(conditions),
        trials=trials,
        seed=seed,
        interface=interface,
        backend=backend,
        calibration=calibration,
        record=record,
        unkeyed=("calibration_path",),
        normalise=_normalise_config,
    )
