"""The one study runner: a study is data (`StudySpec`), run by `run_study` over `run_trial`.

A study is a preset, its cells (preset overrides: the sweep's grid, the count study's N ×
mode, the team study's K × sharing × planning; none for the search study), conditions
(planners), trial seeds, an interface, a VLM backend and an optional observation model.
A study's trial is an episode (`study.trial.run_trial`) unless its spec names another `unit`:
the interface study and the calibration run elicitation items (`study.elicitation`) on the
same runner. `run_study` runs every cell × condition × trial that the trial log has not got yet —
trial i of every cell and condition on seed ``seed + i`` (or ``seeds[i]``), so every
comparison is paired — on any executor (serial, local processes, Ray; ``concurrency``
episodes in threads), with the folder's lock, the kind and same-arguments check of
`config.json`, the durable trial log ``trials.jsonl`` a run killed at any point (even
SIGKILL) resumes from, optional traces, and the study's own tables rebuilt from the log
(every 10 s and at the end). Each study module only builds its spec and writes its report.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from vlmsearch import __version__
from vlmsearch.config import SEED_MAX, Preset, apply_overrides
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.concurrency import ClientLimits, backend_options, process_share
from vlmsearch.study.executors import make_executor
from vlmsearch.study.pending import PendingTrials
from vlmsearch.study.preflight import check_runs
from vlmsearch.study.store import TrialLog, check_or_write_config, normalise_preset, study_lock
from vlmsearch.study.trial import TRIAL_FIELDS, TrialTask, run_trial

__all__ = [
    "StudyCell",
    "StudyRun",
    "StudySpec",
    "TrialUnit",
    "cell_key",
    "cell_preset",
    "check_seeds",
    "check_single_robot",
    "run_study",
    "run_task",
    "run_trial_tasks",
]


class TrialUnit(Protocol):
    """A study's trial when it is not an episode (`study.elicitation.ElicitationUnit`).

    `required`: the fields every record of its trial log holds; `check(arms)`: refuse
    what cannot run before any file is written; `templates(arms, out, save_traces,
    client)`: one frozen task per cell (with ``condition``, ``trial`` and ``seed`` fields
    the engine fills and a ``run()`` that returns the trial's record).
    """

    @property
    def required(self) -> tuple[str, ...]: ...

    def check(self, arms: Sequence[Any]) -> None: ...

    def templates(
        self, arms: Sequence[Any], out: Path, save_traces: bool, client: ClientLimits
    ) -> Sequence[Any]: ...


#: One cell of a study: the preset overrides ((SECTION.FIELD, value as written), ...).
StudyCell = tuple[tuple[str, str], ...]
T = TypeVar("T")


def cell_key(cell: Sequence[tuple[str, str]]) -> str:
    """A cell's stable id: ``sensor.radius=0;vlm.persistent_rate=0.1``."""
    return ";".join(f"{k}={v}" for k, v in cell)


def cell_preset(base: Preset, cell: Sequence[tuple[str, str]]) -> Preset:
    """The base preset with the cell's overrides applied (the dataclasses check the values)."""
    return apply_overrides(base, [f"{k}={v}" for k, v in cell])


def map_digests(presets: Iterable[Preset]) -> dict[str, str]:
    """``world.map`` spec -> the loaded map's digest, for every preset on a map: part of a
    study's identity, so a map file edited between two runs is not resumed into one folder
    (the spec alone names a file, not its content). Empty on the open grid."""
    from vlmsearch.world.maps import load_map

    specs = sorted({p.world.map.strip() for p in presets if p.world.map is not None})
    return {spec: load_map(spec).digest for spec in specs}


def check_single_robot(preset: Preset) -> None:
    """A ConfigError for a team preset: these studies run one robot (teams: `team-study`)."""
    if preset.team.robots != 1:
        raise ConfigError(
            f"team.robots={preset.team.robots}: this study runs one robot; "
            "use `vlmsearch study team` for teams"
        )


def check_seeds(seed: int, n_trials: int) -> None:
    """`ConfigError` unless trial seeds ``seed .. seed + n_trials - 1`` are in [0, `SEED_MAX`]."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"the seed must be a non-negative integer, got {seed!r}")
    if int(seed) + max(int(n_trials), 1) - 1 > SEED_MAX:
        raise ConfigError(f"seed {seed} + {n_trials} trials exceeds the largest seed {SEED_MAX}")


def _check_seed_list(seeds: Sequence[Any]) -> tuple[int, ...]:
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 0 <= s <= SEED_MAX:
            raise ConfigError(f"a seed must be an integer in [0, {SEED_MAX}], got {s!r}")
    if not seeds:
        raise ConfigError("a study needs at least one seed")
    return tuple(int(s) for s in seeds)


@dataclass(frozen=True)
class StudySpec:
    """Everything that determines a study's trials (and nothing that only runs them).

    `record`: what config.json records besides ``study`` and ``preset``, in order; every
    field of it except those in `unkeyed` must agree for a rerun to resume. `cells`: the
    preset overrides of each cell; ``((),)`` is the preset as it is (the search study).
    `seeds`: explicit trial seeds; None for ``seed + i``, i < `trials`. `calibrate`: fit
    each cell's observation model first (once for all with `share_calibration`), cached
    in ``cells/NNN/calibration.json``. `teams`: whether a cell may run several robots.
    `names`: the cells' keys in the log (default `cell_key` of the overrides; needed when
    two cells override nothing, as the baseline study's groups). `cell_conditions` /
    `cell_trials`: per cell, the condition keys it runs and its number of trials (None:
    all of them), for studies whose cells are not a full grid (the stop study's rules are
    certified per condition; the baseline groups run their own planners and trials).
    `unit`: the trial when it is not an episode (then `conditions` are the unit's arms, as
    the interfaces of an elicitation study, and there is no calibration stage).
    `trajectory`: each episode's record also holds its posterior trajectory (``max_pi``,
    ``top_correct`` per step: the stop rule's calibration episodes, `calibrate-stop`).
    """

    kind: str
    preset: Preset
    conditions: tuple[Any, ...]  # `Condition`s, or the `unit`'s arms
    cells: tuple[StudyCell, ...] = ((),)
    trials: int | None = None
    seed: int = 0
    seeds: tuple[int, ...] | None = None
    interface: str | None = None
    backend: BackendSpec = field(default_factory=BackendSpec)
    calibration: dict[str, Any] | None = None
    calibrate: bool = False
    calibration_targets: int = 500
    share_calibration: bool = False
    teams: bool = False
    names: tuple[str, ...] | None = None
    cell_conditions: tuple[tuple[str, ...] | None, ...] | None = None
    cell_trials: tuple[int | None, ...] | None = None
    unit: TrialUnit | None = None
    trajectory: bool = False
    record: Mapping[str, Any] = field(default_factory=dict)
    unkeyed: tuple[str, ...] = ()
    normalise: Callable[[dict[str, Any]], dict[str, Any]] | None = normalise_preset

    @property
    def n_trials(self) -> int:
        if self.seeds is not None:
            return len(self.seeds)
        return self.trials if self.trials is not None else self.preset.trials

    @property
    def keyed_by_cell(self) -> bool:
        """Whether trials carry their cell (a study with axes), not only condition and trial."""
        return self.cells != ((),) or self.names is not None

    @property
    def keys(self) -> tuple[str, ...]:
        """The cells' keys, in order."""
        return self.names if self.names is not None else tuple(cell_key(c) for c in self.cells)

    def presets(self) -> dict[str, Preset]:
        """Each cell's preset by cell key (validates every override)."""
        presets = {
            k: cell_preset(self.preset, c) for k, c in zip(self.keys, self.cells, strict=True)
        }
        if len(presets) != len(self.cells):
            raise ConfigError(f"a {self.kind} study has two cells of one name")
        return presets

    def skipped(self) -> Iterator[tuple[int, str, int]]:
        """(cell, condition key, trial) that the cells' own conditions and trials leave out."""
        n = self.n_trials
        for g in range(len(self.cells)):
            only = self.cell_conditions[g] if self.cell_conditions is not None else None
            upto = self.cell_trials[g] if self.cell_trials is not None else None
            for c in self.conditions:
                if only is not None and c.key not in only:
                    yield from ((g, c.key, i) for i in range(n))
                elif upto is not None:
                    yield from ((g, c.key, i) for i in range(upto, n))


@dataclass
class StudyRun(Generic[T]):
    """A finished (or resumed) run: its trial records in order and what `tables` made."""

    out_dir: Path
    records: list[dict[str, Any]]
    tables: T
    presets: dict[str, Preset]
    resumed: bool
    n_new: int
    wall_s: float


def run_task(task: Any) -> dict[str, Any]:
    """Run one task of any study (module-level: picklable for workers): an episode
    (`TrialTask`, `run_trial`) or a unit's task (its ``run()``)."""
    return run_trial(task) if isinstance(task, TrialTask) else task.run()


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
        for idx, rec in ex.run(run_task, tasks):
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


def _check(spec: StudySpec, presets: Mapping[str, Preset]) -> None:
    """Every setting of every cell, before the folder is touched (`ConfigError`)."""
    from vlmsearch.planning.query_policy import make_query_policy
    from vlmsearch.planning.stopping import make_stop_rule
    from vlmsearch.world.attributes import get_vocabulary

    for p in presets.values():  # rule and policy specs too, before any file is written
        make_stop_rule(p.search.stop, p.search.eta)
        make_query_policy(p.search.query_policy)
        if not spec.teams:
            check_single_robot(p)
        get_vocabulary(p.world.vocabulary)  # a swept vocabulary file is read now, not per cell


def ordered(spec: StudySpec, records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The logged records in cell, condition, trial order (whatever order they finished in)."""
    cells = {k: i for i, k in enumerate(spec.keys)}
    conds = {c.key: i for i, c in enumerate(spec.conditions)}

    def pos(r: Mapping[str, Any]) -> tuple[int, int, int]:
        return (cells.get(r.get("cell", ""), -1), conds.get(r["condition"], -1), int(r["trial"]))

    return [dict(r) for r in sorted(records, key=pos)]


def run_study(
    spec: StudySpec,
    out_dir: Path | str,
    tables: Callable[[Path, list[dict[str, Any]]], T],
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    concurrency: int = 1,
    rpm: float | None = None,
    tpm: float | None = None,
    save_traces: bool = False,
    progress: bool = True,
    desc: str | None = None,
    on_stage: Callable[[str], None] | None = None,
    held: bool = False,
) -> StudyRun[T]:
    """Run (or resume) `spec` in `out_dir`; `tables(out, records)` writes the study's tables.

    Every argument and every cell's first episode are checked before the folder is
    touched. `records` are the logged trials in cell, condition, trial order; each has a
    ``cell`` (its key) when the study has cells. `concurrency`, `rpm`/`tpm` and the
    executor change how the trials run, never a result, so they are not the study's
    identity. `held`: the caller holds the folder's lock and has checked its config.json
    (a study with a stage before its trials, as the stop study's calibration).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    presets = spec.presets()
    if spec.unit is None:
        _check(spec, presets)
    n_trials = spec.n_trials
    seeds = _check_seed_list(spec.seeds) if spec.seeds is not None else None
    if seeds is None:
        check_seeds(spec.seed, n_trials)
    first_seed = seeds[0] if seeds is not None else spec.seed
    # every argument is checked before the folder is touched: a bad executor must not
    # leave a config.json that makes the next run claim it resumed
    ex = make_executor(executor, workers=workers, address=address, concurrency=concurrency)
    client = _client_share(ClientLimits(concurrency, rpm, tpm), executor, workers)
    backend = spec.backend.for_preset(spec.preset)
    backend_options(backend.backend_kind, backend.capabilities, client)
    interface = spec.interface or spec.preset.search.interface
    if spec.unit is not None:
        spec.unit.check(spec.conditions)
    else:
        check_runs(
            presets.values(),
            spec.conditions,
            seed=first_seed,
            interface=interface,
            observation_model=spec.calibration,
        )
    maps = map_digests(presets.values())
    config = {
        "study": spec.kind,
        "preset": spec.preset.to_dict(),
        **spec.record,
        **({"maps": maps} if maps else {}),  # open-grid studies: config.json as before
        "package_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    keys = (
        "study",
        "preset",
        *(k for k in spec.record if k not in spec.unkeyed),
        *(("maps",) if maps else ()),
    )
    with nullcontext(out) if held else study_lock(out):
        resumed = held or check_or_write_config(
            out, config, key_fields=keys, normalise=spec.normalise
        )
        models: dict[str, dict[str, Any] | None] = dict.fromkeys(presets, spec.calibration)
        if spec.calibrate and spec.unit is None:
            say = on_stage or (lambda _line: None)
            models.update(_calibrations(out, presets, spec, interface, say))
        by_cell = spec.keyed_by_cell
        key = ("cell", "condition", "trial") if by_cell else ("condition", "trial")
        required = TRIAL_FIELDS if spec.unit is None else spec.unit.required
        log = TrialLog(out / "trials.jsonl", key, required=required)
        cell_keys = list(presets)
        templates: Sequence[Any] = [  # one per cell; each pending task gets its condition,
            TrialTask(  # trial and seed
                preset=p.to_dict(),
                condition=spec.conditions[0],
                trial=0,
                seed=spec.seed,
                interface=interface,
                backend=spec.backend.for_preset(p),
                observation_model=models[k],
                trace_dir=_trace_dir(out, g, by_cell) if save_traces else None,
                client=client,
                trajectory=spec.trajectory,
            )
            for g, (k, p) in enumerate(presets.items())
            if spec.conditions
        ]
        if spec.unit is not None and spec.conditions:
            templates = spec.unit.templates(spec.conditions, out, save_traces, client)
        cell_of = {k: g for g, k in enumerate(cell_keys)}
        logged = (
            (cell_of.get(r.get("cell", ""), -1), r["condition"], r["trial"]) for r in log.records()
        )
        done = itertools.chain(logged, spec.skipped())  # what the cells leave out is "done"
        tasks = PendingTrials(templates, spec.conditions, n_trials, spec.seed, done, seeds=seeds)

        def flush() -> T:
            return tables(out, ordered(spec, log.records()))

        def tag(idx: int, rec: dict[str, Any]) -> dict[str, Any]:
            return {"cell": cell_keys[tasks.cell(idx)], **rec} if by_cell else rec

        n_new = run_trial_tasks(ex, tasks, log, desc or f"{spec.kind} study", progress, flush, tag)
        made = flush()
    records = ordered(spec, log.records())
    return StudyRun(out, records, made, presets, resumed, n_new, time.perf_counter() - t0)


def _trace_dir(out: Path, g: int, by_cell: bool) -> str:
    """Where cell `g` writes its traces: ``traces/`` (no cells) or ``cells/NNN/traces/``."""
    return str(out / "cells" / f"{g:03d}" / "traces" if by_cell else out / "traces")


def _calibrations(
    out: Path,
    presets: dict[str, Preset],
    spec: StudySpec,
    interface: str,
    say: Callable[[str], None],
) -> dict[str, dict[str, Any]]:
    """Each cell's fitted observation model (cached in cells/<n>/calibration.json).

    With `spec.share_calibration`, one calibration (the first cell's) is copied into every
    cell's folder: the count study's axes change nothing a calibration sees.
    """
    import shutil

    from vlmsearch.belief.calibration_format import load_calibration

    share, n_targets, seed = spec.share_calibration, spec.calibration_targets, spec.seed
    models: dict[str, dict[str, Any]] = {}
    paths = [out / "cells" / f"{i:03d}" / "calibration.json" for i in range(len(presets))]
    have = next((p for p in paths if p.exists()), None) if share else None
    for i, (key, preset) in enumerate(presets.items()):
        path = paths[i]
        if share and have is not None and not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(have, path)
        if path.exists():
            cal = load_calibration(path)
        else:
            say("calibrating once for every cell" if share else
                f"calibrating cell {i + 1}/{len(presets)}: {key}")  # fmt: skip
            cal = calibrate_cell(preset, spec.backend.for_preset(preset), interface, n_targets,
                                 seed)  # fmt: skip
            cal.save(path)
            have = path
        models[key] = cal.observation_model.to_dict()
    return models


def calibrate_cell(
    preset: Preset, spec: BackendSpec, interface: str, n_targets: int, seed: int
) -> Any:
    """Fit one cell's calibration on the calibration split rendered as that cell renders."""
    from vlmsearch.study.calibration_study import run_calibration
    from vlmsearch.study.interface_answers import preset_blur

    return run_calibration(
        build_backend(spec),
        interface,
        n_targets=n_targets,
        vocabulary=preset.world.vocabulary,
        seed=seed,
        blur=preset_blur(preset.blur),
        image_size=preset.world.image_size,
        appearance_jitter=preset.world.appearance_jitter,
        world_engine=preset.world.engine,
        preset=preset,
    )
