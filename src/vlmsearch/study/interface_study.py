"""The VLM uncertainty-interface study (paper §V-A, Fig. 2): every interface on seeded targets.

For each condition × target × interface, one `query_vlm` call asks every attribute of the
vocabulary (one multi-attribute request where the interface allows it; Token-Logprob asks
one attribute per request). Every answer becomes one row of the answer table
(`ANSWER_COLUMNS`), failed ones included. Metrics (`vlmsearch.study.metrics`, definitions
pinned there and in DESIGN §5) are computed per condition × interface × attribute and pooled
over attributes (``attribute == "all"``), each with a 95 % percentile-bootstrap CI.

Design choices (documented because the tables mean them):

* **Conditions.** ``blur-uniform`` (default): each target's view is blurred at a level drawn
  from Uniform[0, 1], the paper's search setting. ``sharp``: the *paired sharp twin* of the
  same targets — same objects, poses and camera noise, blur 0 (`make_target_set` with the
  same seed and ``blur="sharp"``). Comparing the two isolates what blur does; the sharp
  condition is the classic clean-image benchmark. A study run with ``blur="sharp"`` has only
  the sharp condition; a fixed level c gives ``blur-c`` plus ``sharp``.
* **Failures.** A malformed answer (`MalformedAnswerError`) is recorded with its error type
  and raw text and no distribution. Metrics exclude it (`n` counts the answers scored) and
  report ``failures`` (answers that failed) and ``failure_rate`` = failures / (n + failures)
  per row, so an interface cannot look well calibrated by failing on hard images.
* **Pooling.** ``attribute == "all"`` pools the answers of every attribute; distributions of
  attributes with fewer values are zero-padded to the largest K, which leaves accuracy, NLL,
  Brier, ECE and FCR unchanged. Bootstrap CIs resample answers (1000 resamples).
* **Seeds.** The query seed of (condition, target, interface) is derived from the study seed
  and stable names, so results do not depend on interface order, chunking or workers.

Outputs (`InterfaceStudyResult.save`): ``metrics.csv``, ``answers.parquet`` (CSV when pyarrow
is missing), ``config.json`` and the figure ``interfaces.png``.

The study is split by concern: collecting answers (`vlmsearch.study.interface_answers`),
metrics (`vlmsearch.study.interface_metrics`) and planning a run's cost
(`vlmsearch.study.interface_plan`); this module runs it and writes its outputs, and
re-exports the names of the others so that their old import paths keep working.
"""

from __future__ import annotations

import datetime as _dt
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.interface_answers import (
    ANSWER_COLUMNS,
    collect_answers,
    condition_name,
    parse_interfaces,
    wrap_cache,
    write_answers,
)
from vlmsearch.study.interface_metrics import (
    N_BOOT,
    failed_answers,
    summarize_answers,
)
from vlmsearch.study.store import read_config
from vlmsearch.study.targets import TargetSet
from vlmsearch.util import atomic_write, atomic_write_json, package_version
from vlmsearch.vlm.base import Backend, Usage
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.interfaces.base import ElicitationInterface

__all__ = [
    "InterfaceStudyResult",
    "run_interface_study",
]

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class InterfaceStudyResult:
    """Answers, metrics and the configuration of one interface study."""

    answers: pd.DataFrame
    metrics: pd.DataFrame
    config: Mapping[str, Any]

    def pooled(self, condition: str | None = None) -> pd.DataFrame:
        """The pooled (attribute == "all") rows, optionally of one condition."""
        m = self.metrics[self.metrics["attribute"] == "all"]
        return m if condition is None else m[m["condition"] == condition]

    def save(self, out_dir: Path | str, *, figure: bool = True) -> dict[str, Path]:
        """Write metrics.csv, answers.parquet (or .csv), config.json and the figures.

        Figures: interfaces.png and reliability.png, each with a .pdf and .svg beside it.
        """
        out = Path(out_dir)
        paths: dict[str, Path] = {}
        paths["metrics"] = out / "metrics.csv"
        atomic_write(paths["metrics"], lambda p: self.metrics.to_csv(p, index=False))
        paths["answers"] = write_answers(self.answers, out)
        paths["config"] = out / "config.json"
        atomic_write_json(paths["config"], dict(self.config))
        if figure:
            from vlmsearch.study.plots import plot_interface_study

            paths["figure"] = plot_interface_study(
                self.metrics,
                self.answers,
                out / "interfaces.png",
                interfaces=list(self.config.get("interfaces", [])) or None,
                title=_figure_title(self.config),
            )
            paths["reliability"] = out / "reliability.png"
        return paths

    def table(
        self, condition: str | None = None, *, per_attribute: bool = True, ci: bool = False
    ) -> Any:
        """A rich `Table` of the metrics (pooled rows bold); `ci` adds the 95 % CIs."""
        from rich.table import Table

        m = self.metrics
        if condition is not None:
            m = m[m["condition"] == condition]
        if not per_attribute:
            m = m[m["attribute"] == "all"]
        caption = None if ci else "95 % bootstrap CIs: metrics.csv (*_lo, *_hi)"
        title = "Interface study" + (f": {condition}" if condition is not None else "")
        t = Table(title=title, caption=caption, header_style="bold")
        columns = [
            ("condition", "left"),
            ("interface", "left"),
            ("attribute", "left"),
            ("acc", "right"),
            ("NLL", "right"),
            ("Brier", "right"),
            ("ECE", "right"),
            ("FCR@.9", "right"),
            ("cover", "right"),
            ("n", "right"),
            ("fail", "right"),
        ]
        if condition is not None:
            columns = columns[1:]
        for col, just in columns:
            t.add_column(col, justify=just, no_wrap=True, min_width=len(col))  # type: ignore[arg-type]
        show = _ci if ci else (lambda r, name: _fmt(r[name]))
        rows = list(m.iterrows())
        for i, (_, r) in enumerate(rows):
            pooled = r["attribute"] == "all"
            last = i + 1 == len(rows) or rows[i + 1][1]["condition"] != r["condition"]
            cells = [
                str(r["condition"]),
                str(r["interface"]),
                str(r["attribute"]),
                show(r, "accuracy"),
                show(r, "nll"),
                show(r, "brier"),
                show(r, "ece"),
                show(r, "fcr"),
                _fmt(r["coverage"], 2),
                str(int(r["n"])),
                str(int(r["failures"])),
            ]
            t.add_row(
                *(cells[1:] if condition is not None else cells),
                style="bold" if pooled else None,
                end_section=pooled and (per_attribute or last),
            )
        return t


def _fmt(x: float, digits: int = 3) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _ci(row: pd.Series, name: str) -> str:
    lo, hi = row[f"{name}_lo"], row[f"{name}_hi"]
    if not np.isfinite(row[name]):
        return "—"
    if np.isfinite(lo) and np.isfinite(hi):
        return f"{row[name]:.3f} [{lo:.3f},{hi:.3f}]"
    return f"{row[name]:.3f}"


def _figure_title(config: Mapping[str, Any]) -> str:
    model = config.get("model") or config.get("backend", "")
    n = config.get("n_targets", "?")
    return f"Uncertainty elicitation on {model}: {n} targets per condition"


def run_interface_study(
    backend: Backend | BackendSpec,
    interfaces: Sequence[str | ElicitationInterface] | str,
    targets: TargetSet | Mapping[str, TargetSet],
    *,
    seed: int = 0,
    n_boot: int = N_BOOT,
    cache: Any = None,
    workers: int = 1,
    progress: bool = True,
    out: Path | str | None = None,
    figure: bool = True,
    extra_config: Mapping[str, Any] | None = None,
    on_condition: Callable[[str], None] | None = None,
    preset: Preset | None = None,
    engine: Mapping[str, Any] | None = None,
) -> InterfaceStudyResult:
    """Run the interface study and (if `out` is given) write its files.

    `targets` is one `TargetSet` (one condition, named by `condition_name`) or a mapping
    condition -> target set, e.g. `make_study_targets(...)` for the blurred + sharp design.
    `interfaces` is a sequence of names/instances, "all" or a comma list. See the module
    docstring for conditions, failures and pooling. `preset` (the effective preset the
    targets and the backend were built from) is recorded in config.json.

    `backend`: a backend object, or a `BackendSpec` (built in each worker: what process
    executors need). Without `out` the items run in this process (`workers` threads). With
    `out` the study runs on the study engine (`engine.run_study`; one trial is one
    interface asked about one target, `study.elicitation`): the folder's lock, kind and
    same-study check, the trial log ``trials.jsonl`` a killed run resumes from (to the
    same files), and `engine`'s run options (``executor``, ``workers``, ``address``,
    ``concurrency``, ``save_traces``: the raw answers of each item under ``traces/``;
    default: `workers` threads in this process).
    """
    if out is not None:
        return _on_engine(
            backend, interfaces, targets, out, seed=seed, n_boot=n_boot, cache=cache,
            workers=workers, progress=progress, figure=figure, extra_config=extra_config,
            on_condition=on_condition, preset=preset, engine=engine,
        )  # fmt: skip
    run = functools.partial(
        _run_interface_study,
        backend,
        interfaces,
        targets,
        seed=seed,
        n_boot=n_boot,
        cache=cache,
        workers=workers,
        progress=progress,
        extra_config=extra_config,
        on_condition=on_condition,
        preset=preset,
    )
    return run()


def _run_interface_study(
    backend: Backend | BackendSpec,
    interfaces: Sequence[str | ElicitationInterface] | str,
    targets: TargetSet | Mapping[str, TargetSet],
    *,
    seed: int = 0,
    n_boot: int = N_BOOT,
    cache: Any = None,
    workers: int = 1,
    progress: bool = True,
    extra_config: Mapping[str, Any] | None = None,
    on_condition: Callable[[str], None] | None = None,
    preset: Preset | None = None,
) -> InterfaceStudyResult:
    from vlmsearch.study.elicitation import live_backend

    be = live_backend(backend)
    if isinstance(interfaces, str):
        interfaces = parse_interfaces(interfaces)
    itfs = [get_interface(i) for i in interfaces]
    sets = _target_sets(targets)
    be = wrap_cache(be, cache)
    for itf in itfs:
        itf.check(be.capabilities)
    t0 = time.perf_counter()
    usages: list[Usage] = []
    frames = []
    for cond, ts in sets.items():
        if on_condition is not None:
            on_condition(cond)
        frames.append(
            collect_answers(
                be,
                itfs,
                ts,
                seed=seed,
                condition=cond,
                workers=workers,
                progress=progress,
                usage_sink=usages,
            )
        )
    answers = pd.concat(frames, ignore_index=True)
    query_s = time.perf_counter() - t0
    config = {
        "study": "interface",
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "package_version": package_version(),
        **_identity(be, itfs, sets, seed),
        "preset": None if preset is None else preset.to_dict(),
        "n_boot": int(n_boot),
    }
    return _result(answers, config, usages, be, seed, n_boot, query_s, t0, extra_config)


def _target_sets(targets: TargetSet | Mapping[str, TargetSet]) -> dict[str, TargetSet]:
    sets = (
        {condition_name(targets.blur): targets} if isinstance(targets, TargetSet) else dict(targets)
    )
    if not sets:
        raise ConfigError("no target set given")
    return sets


def _identity(
    backend: Any, itfs: Sequence[ElicitationInterface], sets: Mapping[str, TargetSet], seed: int
) -> dict[str, Any]:
    """What decides the study's answers (config.json; a rerun must agree to resume)."""
    first = next(iter(sets.values()))
    return {
        "format_version": FORMAT_VERSION,
        "backend": getattr(backend, "name", type(backend).__name__),
        "model": getattr(backend, "model", None),
        "interfaces": [i.name for i in itfs],
        "interface_params": {i.name: _params(i) for i in itfs},
        "conditions": list(sets),
        "targets": {c: ts.describe() for c, ts in sets.items()},
        "n_targets": len(first),
        "vocabulary": first.vocabulary.to_dict(),
        "split": first.split,
        "seed": int(seed),
    }


def _result(
    answers: pd.DataFrame,
    config: dict[str, Any],
    usages: Sequence[Usage],
    backend: Any,
    seed: int,
    n_boot: int,
    query_s: float,
    t0: float,
    extra_config: Mapping[str, Any] | None,
) -> InterfaceStudyResult:
    """The metrics of `answers` and the full config.json (`config` plus the run's counts)."""
    metrics = summarize_answers(answers, seed=seed, n_boot=n_boot)
    usage = Usage()
    for u in usages:
        usage = usage + u
    failed = failed_answers(answers)
    config = {
        **config,
        "n_queries": len(answers.drop_duplicates(["condition", "target_id", "interface"])),
        "n_answers": len(answers),
        "n_failed_answers": int(failed.sum()),
        "n_requests": int(
            answers.drop_duplicates(["condition", "target_id", "interface"])["n_requests"].sum()
        ),
        "cached_queries": int(
            answers.drop_duplicates(["condition", "target_id", "interface"])["cached"].sum()
        ),
        "usage": {
            "prompt_tokens": usage.prompt_tokens,
            "completion_tokens": usage.completion_tokens,
        },
        "elapsed_query_s": round(query_s, 3),
        "elapsed_s": round(time.perf_counter() - t0, 3),
        "quality_measure": "vlmsearch.vlm.quality.image_quality",
        "metrics": "see vlmsearch.study.metrics (DESIGN §5): NLL in nats, Brier multi-class sum, "
        "ECE top-label 15 equal-width bins (ece10: 10), FCR@0.9 with coverage; failed answers "
        "excluded and counted in failures",
    }
    meter = getattr(backend, "meter", None)
    if meter is not None and hasattr(meter, "snapshot"):
        snap = meter.snapshot()
        config["cost_usd"] = snap.cost_usd
        config["backend_requests"] = snap.requests
        config["backend_retries"] = snap.retries
    if extra_config:
        config.update(extra_config)
    return InterfaceStudyResult(answers=answers, metrics=metrics, config=config)


def _on_engine(
    backend: Any,
    interfaces: Sequence[str | ElicitationInterface] | str,
    targets: TargetSet | Mapping[str, TargetSet],
    out: Path | str,
    *,
    seed: int,
    n_boot: int,
    cache: Any,
    workers: int,
    progress: bool,
    figure: bool,
    extra_config: Mapping[str, Any] | None,
    on_condition: Callable[[str], None] | None,
    preset: Preset | None,
    engine: Mapping[str, Any] | None,
) -> InterfaceStudyResult:
    """The study on `engine.run_study` (`elicitation.elicit_on_engine`): cells are the
    conditions, arms the interfaces, trial i is target i; the tables are made at the end."""
    from vlmsearch.study.elicitation import answer_rows, elicit_on_engine, live_backend

    t0 = time.perf_counter()
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    names = parse_interfaces(interfaces) if isinstance(interfaces, str) else interfaces
    itfs = [get_interface(i) for i in names]
    sets = _target_sets(targets)
    be = live_backend(backend)  # unwrapped: its name, model and meter go to config.json
    extra = dict(extra_config or {})
    expected = len(sets) * len(itfs) * len(next(iter(sets.values())))
    keys = [i.name for i in itfs]

    def tables(folder: Path, records: list[dict[str, Any]]) -> InterfaceStudyResult | None:
        """The answer table, metrics and files, once every item is in."""
        if len(records) < expected:
            return None
        rows = answer_rows(records, list(sets), keys)
        answers = pd.DataFrame(rows, columns=list(ANSWER_COLUMNS))
        usages = [Usage(int(r["prompt_tokens"]), int(r["completion_tokens"])) for r in records]
        config = read_config(folder) or {}
        query_s = time.perf_counter() - t0
        result = _result(answers, config, usages, be, seed, n_boot, query_s, t0, extra)
        result.save(folder, figure=figure)
        return result

    for cond in sets:
        if on_condition is not None:
            on_condition(cond)
    result: InterfaceStudyResult = elicit_on_engine(
        "interface", backend, itfs, sets, out, tables, seed=seed, preset=preset,
        record={**_identity(be, itfs, sets, seed), "n_boot": int(n_boot), **extra},
        unkeyed=("n_boot", *extra), cache=cache, workers=workers, progress=progress,
        engine=engine,
    )  # fmt: skip
    return result


def _params(itf: ElicitationInterface) -> dict[str, Any]:
    if is_dataclass(itf):
        return {f.name: getattr(itf, f.name) for f in fields(itf)}
    return {}
