"""The elicitation trial: one interface asked about one target, the unit the engine runs.

The interface study and the calibration ask a VLM about rendered targets instead of running
episodes. Their trial (`ElicitTask`) is one (target set, interface, target) item: it renders
target ``trial`` of its set, asks every attribute through the interface with the query
seed of (study seed, condition, target, interface) and returns the answer rows of that one
query. Why an item, not a chunk of targets: the query seed was already per item, so an item
is the smallest independent piece of work — a killed run loses only the items in flight, the
executors balance evenly, and no chunk size has to enter the study's identity. An item is
a few milliseconds of the embedded VLM, so its log line (one fsync) is the cost to watch.

`ElicitationUnit` tells `engine.run_study` how to build and check these trials; `answer_rows`
puts the logged items back into the answer table in the order the studies always had
(condition, target, interface). `collect_items` runs the same trials without a folder.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.concurrency import ClientLimits
from vlmsearch.study.targets import BlurSpec, Split, TargetSet, make_target_set

__all__ = [
    "ELICIT_FIELDS",
    "ElicitTask",
    "ElicitationUnit",
    "InterfaceArm",
    "TargetSpec",
    "answer_rows",
    "collect_items",
    "elicit_on_engine",
    "live_backend",
]

#: What every elicitation trial record holds (besides its cell).
ELICIT_FIELDS = ("condition", "trial", "seed", "rows", "prompt_tokens", "completion_tokens")


@dataclass(frozen=True)
class TargetSpec:
    """The arguments of one `make_target_set` (picklable: each worker renders its own)."""

    n: int
    vocabulary: Any  # a name or a `Vocabulary`
    split: Split = "eval"
    seed: int = 0
    blur: BlurSpec = "uniform"
    image_size: int = 64
    appearance_jitter: float = 0.0
    world_engine: str = "grid"


@functools.lru_cache(maxsize=8)
def _target_set(spec: TargetSpec) -> TargetSet:
    """The target set of `spec`, rendered once per process."""
    return make_target_set(
        spec.n,
        spec.vocabulary,
        split=spec.split,
        seed=spec.seed,
        blur=spec.blur,
        image_size=spec.image_size,
        appearance_jitter=spec.appearance_jitter,
        world_engine=spec.world_engine,
    )


@dataclass(frozen=True)
class InterfaceArm:
    """One arm of an elicitation study: an interface (its `key` is the interface name)."""

    key: str
    interface: Any  # an `ElicitationInterface` (its parameters travel with it)

    @property
    def label(self) -> str:
        return self.key


@dataclass(frozen=True)
class ElicitTask:
    """Ask `condition`'s interface about target `trial` of `targets` (a study's one item).

    `targets`: a `TargetSpec` (each worker renders the set once) or the set itself
    (in-process executors: a set is large to pickle per task). `label`: the study
    condition the answers are filed under (``blur-uniform``, ``sharp``, the calibration's
    blur). `backend`: a `BackendSpec` (built once per worker) or a backend object
    (in-process executors only). `seed`: the engine's trial seed; the query seed is
    derived from `study_seed` and the names, as it always was.
    """

    targets: TargetSpec | TargetSet
    label: str
    study_seed: int
    backend: Any
    condition: InterfaceArm | None = None
    trial: int = 0
    seed: int = 0
    client: ClientLimits = field(default_factory=ClientLimits)
    trace_dir: str | None = None

    def run(self) -> dict[str, Any]:
        """The item's record: its answer rows (one per attribute) and token usage."""
        from vlmsearch.study.interface_answers import target_rows

        assert self.condition is not None
        be = self.backend
        if isinstance(be, BackendSpec):
            be = build_backend(be, self.client)
        ts = self.targets if isinstance(self.targets, TargetSet) else _target_set(self.targets)
        rows, usage = target_rows(
            be, [self.condition.interface], ts[self.trial], self.trial, ts.vocabulary,
            self.label, self.study_seed,
        )  # fmt: skip
        if self.trace_dir is not None:
            self._write_trace(rows)
        return {
            "condition": self.condition.key,
            "trial": self.trial,
            "seed": self.seed,
            "rows": rows,
            "prompt_tokens": int(usage.prompt_tokens),
            "completion_tokens": int(usage.completion_tokens),
        }

    def _write_trace(self, rows: list[dict[str, Any]]) -> None:
        """The raw VLM answers of this item and what they parsed to."""
        from vlmsearch.util import atomic_write_json

        assert self.condition is not None
        path = Path(self.trace_dir or ".") / f"{self.condition.key}_target{self.trial:04d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        first = rows[0] if rows else {}
        atomic_write_json(
            path,
            {
                "condition": self.label,
                "interface": self.condition.key,
                "target_id": first.get("target_id"),
                "raw": json.loads(first.get("raw", "[]")),
                "answers": {
                    r["attribute"]: {k: r[k] for k in ("distribution", "error", "error_message")}
                    for r in rows
                },
            },
        )


@dataclass(frozen=True)
class ElicitationUnit:
    """How `engine.run_study` runs an elicitation study: per cell (a study condition, by its
    label) the target set; the arms are the interfaces; trial i is target i."""

    sets: Mapping[str, TargetSpec | TargetSet]
    backend: Any
    seed: int = 0

    required = ELICIT_FIELDS

    def check(self, arms: Sequence[InterfaceArm]) -> None:
        """Every interface can be asked of this backend (`CapabilityError` before any file)."""
        if isinstance(self.backend, BackendSpec):
            caps = build_backend(self.backend).capabilities
        else:
            caps = self.backend.capabilities
        for arm in arms:
            arm.interface.check(caps)

    def templates(
        self, arms: Sequence[InterfaceArm], out: Path, save_traces: bool, client: ClientLimits
    ) -> list[ElicitTask]:
        """One task per cell; the engine gives each pending one its interface and target."""
        return [
            ElicitTask(
                targets=spec,
                label=label,
                study_seed=self.seed,
                backend=self.backend,
                condition=arms[0],
                client=client,
                trace_dir=str(out / "traces" / label) if save_traces else None,
            )
            for label, spec in self.sets.items()
        ]


def answer_rows(
    records: Sequence[Mapping[str, Any]], cells: Sequence[str], arms: Sequence[str]
) -> list[dict[str, Any]]:
    """The answer rows of logged items, condition-major, then target, then interface."""
    cell = {c: i for i, c in enumerate(cells)}
    arm = {a: i for i, a in enumerate(arms)}

    def pos(r: Mapping[str, Any]) -> tuple[int, int, int]:
        return cell.get(r.get("cell", cells[0]), -1), int(r["trial"]), arm.get(r["condition"], -1)

    return [row for r in sorted(records, key=pos) for row in r["rows"]]


def collect_items(
    tasks: Sequence[ElicitTask],
    workers: int = 1,
    on_done: Callable[[], object] | None = None,
) -> list[dict[str, Any]]:
    """Run `tasks` in this process (`workers` threads) without a study folder; the records
    in task order (`on_done` after each)."""
    from vlmsearch.study.executors import SerialExecutor, ThreadExecutor

    ex = SerialExecutor() if workers <= 1 else ThreadExecutor(workers)
    done: dict[int, dict[str, Any]] = {}
    for i, rec in ex.run(_run, tasks):
        done[i] = rec
        if on_done is not None:
            on_done()
    return [done[i] for i in range(len(tasks))]


def _run(task: ElicitTask) -> dict[str, Any]:
    return task.run()


def live_backend(backend: Any) -> Any:
    """The backend object of `backend` (a `BackendSpec` is built: once per process)."""
    return build_backend(backend) if isinstance(backend, BackendSpec) else backend


def target_spec(ts: TargetSet) -> TargetSpec:
    """The `TargetSpec` that renders `ts` again, checked (a subset cannot be re-rendered)."""
    from vlmsearch.errors import ConfigError

    blur: Any = ts.blur if ts.blur in ("uniform", "sharp") else float(ts.blur)
    split: Split = "calibration" if ts.split == "calibration" else "eval"
    spec = TargetSpec(len(ts), ts.vocabulary, split, ts.seed, blur, ts.image_size,
                      ts.appearance_jitter, ts.engine)  # fmt: skip
    if _target_set(spec).image_hashes() != ts.image_hashes():
        raise ConfigError(
            "these targets are not a whole make_target_set: pass a backend object "
            "(in-process executors) instead of a BackendSpec"
        )
    return spec


def elicit_on_engine(
    kind: str,
    backend: Any,
    interfaces: Sequence[Any],
    sets: Mapping[str, TargetSet],
    out: Path | str,
    tables: Callable[[Path, list[dict[str, Any]]], Any],
    *,
    seed: int,
    preset: Any,
    record: Mapping[str, Any],
    unkeyed: Sequence[str] = (),
    cache: Any = None,
    workers: int = 1,
    progress: bool = True,
    engine: Mapping[str, Any] | None = None,
) -> Any:
    """Run an elicitation study on `engine.run_study` and return what `tables` made.

    Cells are the conditions of `sets` (by label), the arms the `interfaces` (objects),
    trial i is target i of every set. `backend`: a `BackendSpec` (targets then travel as a
    `TargetSpec`, so process executors work) or a backend object; `cache` is its response
    cache. `engine`: run options (executor, workers, address, concurrency, save_traces);
    default `workers` threads in this process. `tables(out, records)` is called with the
    logged items (flushes and the end, under the folder's lock).
    """
    from vlmsearch.config import get_preset
    from vlmsearch.study.engine import StudySpec, run_study
    from vlmsearch.study.interface_answers import wrap_cache

    spec_be = backend if isinstance(backend, BackendSpec) else None
    if spec_be is not None and cache is not None:
        spec_be = dataclasses.replace(spec_be, cache_path=str(cache))
    be: Any = spec_be if spec_be is not None else wrap_cache(backend, cache)
    run_as = {"progress": progress, **(engine or {"executor": "local", "concurrency": workers})}
    if run_as.get("executor", "local") == "local" and run_as.get("workers") is None:
        run_as["workers"] = 1  # threads in this process unless worker processes are asked
    n = {len(ts) for ts in sets.values()}
    if len(n) != 1:
        from vlmsearch.errors import ConfigError

        raise ConfigError(f"every condition of a {kind} study needs as many targets")
    unit = ElicitationUnit(
        {c: target_spec(ts) if spec_be is not None else ts for c, ts in sets.items()}, be, seed
    )
    spec = StudySpec(
        kind=kind,
        preset=preset if preset is not None else get_preset("paper"),
        conditions=tuple(InterfaceArm(i.name, i) for i in interfaces),
        cells=tuple(() for _ in sets),
        names=tuple(sets),
        trials=n.pop(),
        backend=spec_be or BackendSpec(),
        unit=unit,
        record=record,
        unkeyed=tuple(unkeyed),
    )
    return run_study(spec, out, tables, desc=f"{kind} study", **run_as).tables
