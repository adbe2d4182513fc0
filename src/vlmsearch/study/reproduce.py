"""The reproduce pipeline: calibration → interface study → search study → report.md.

`reproduce` runs the paper's three experiments in order into one folder and writes the
report beside them; `vlmsearch reproduce` is a thin front over it. Sizes are data
(`ReproduceSize`: `QUICK`, `FULL`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vlmsearch.belief.calibration_format import Calibration
from vlmsearch.config import Preset, get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.backends import BackendSpec, build_backend
from vlmsearch.study.calibration_study import run_calibration
from vlmsearch.study.concurrency import ClientLimits
from vlmsearch.study.conditions import PAPER_CONDITIONS
from vlmsearch.study.engine import check_seeds, check_single_robot
from vlmsearch.study.executors import make_executor
from vlmsearch.study.fidelity import block_seed, check_blocks, fidelity_frame, fidelity_lines
from vlmsearch.study.interface_answers import make_study_targets, parse_interfaces, preset_blur
from vlmsearch.study.interface_plan import StudyPlan, plan_study
from vlmsearch.study.interface_study import InterfaceStudyResult, run_interface_study
from vlmsearch.study.preflight import check_runs
from vlmsearch.study.report import calibration_summary, usage_line, write_report
from vlmsearch.study.search_study import SearchStudyResult, run_search_study
from vlmsearch.study.search_summary import paired_tests
from vlmsearch.study.store import study_lock
from vlmsearch.util import atomic_write_text, package_version
from vlmsearch.vlm.base import is_local
from vlmsearch.vlm.interfaces import get_interface

__all__ = [
    "FULL",
    "QUICK",
    "ReproducePlan",
    "ReproduceResult",
    "ReproduceSize",
    "preset_overrides",
    "reproduce",
]


@dataclass(frozen=True)
class ReproduceSize:
    """How big each stage is: calibration and interface-study targets, trials, resamples."""

    calibration_targets: int
    interface_targets: int
    trials: int
    n_boot: int


#: `--quick`: a small but complete run (well under a minute on 2 cores).
QUICK = ReproduceSize(calibration_targets=240, interface_targets=150, trials=8, n_boot=300)
#: The paper's sizes: 500 targets, 7 conditions x 40 paired trials.
FULL = ReproduceSize(calibration_targets=500, interface_targets=500, trials=40, n_boot=1000)


@dataclass(frozen=True)
class ReproducePlan:
    """What a run will send, shown to `confirm` before the first query."""

    backend: Any
    spec: BackendSpec
    interface: str
    interface_plan: StudyPlan
    search_trials: int


@dataclass(frozen=True, eq=False)
class ReproduceResult:
    """The files a run wrote, the three stages' results and their wall times (seconds)."""

    out: Path
    report_path: Path
    calibration_path: Path
    calibration: Calibration
    interface_study: InterfaceStudyResult
    search_study: SearchStudyResult
    usage: str
    timings: Mapping[str, float]
    #: the held-out blocks' search studies (``blocks``; empty without) and the §V-B table
    #: per block and pooled (`study.fidelity.fidelity_frame`; None without blocks)
    blocks: tuple[SearchStudyResult, ...] = ()
    fidelity: Any = None

    @property
    def summary(self) -> Any:
        """The search study's summary table (one row per condition)."""
        return self.search_study.summary


def reproduce(
    out: Path | str,
    *,
    quick: bool = False,
    size: ReproduceSize | None = None,
    preset: str | Preset = "paper",
    interface: str = "direct-score",
    seed: int = 0,
    trials: int | None = None,
    workers: int | None = None,
    executor: str = "local",
    backend: str = "embedded",
    model: str | None = None,
    base_url: str | None = None,
    progress: bool = True,
    confirm: Callable[[ReproducePlan], None] | None = None,
    on_stage: Callable[[str], None] | None = None,
    concurrency: int = 1,
    rpm: float | None = None,
    tpm: float | None = None,
    capabilities: str | None = None,
    blocks: int = 0,
) -> ReproduceResult:
    """Run calibration, the interface study and the search study; write `out`/report.md.

    `blocks` = K > 0 also runs the search study on K held-out seed blocks (block b: seeds
    ``seed + b·trials`` on, `study.fidelity`) into ``blocks/blockB/``, with the same
    calibration, and writes ``fidelity.csv`` and the report's held-out section: the §V-B
    numbers per block and pooled, under the lenient and the strict rule.

    Files: ``calibration.json``, ``interface/`` (metrics.csv, answers.parquet, config.json,
    interfaces, reliability), ``search/`` (trials.csv, summary.csv, survival.csv,
    paired_tests.csv, config.json, outcomes, beta_trend; each figure as .png, .pdf, .svg) and
    ``report.md``; with ``backend="openai"`` also the response cache ``responses.sqlite``.
    `size` overrides the `QUICK`/`FULL` sizes `quick` picks; `trials` overrides its trials
    per condition. `confirm` (if given) sees the plan before the first query and may raise
    to stop; `on_stage` receives one line as each stage starts.

    `preset` (a name, or the effective `Preset` after overrides) drives all three stages:
    the calibration and interface-study targets take its vocabulary, image size, appearance
    jitter and blur range, the embedded VLM its `vlm` section, the search all of it.
    `concurrency` (targets or episodes in flight), `rpm`/`tpm` (rate limits) and
    `capabilities` (what a remote server lacks) are as in `study.concurrency`.
    """
    size = size or (QUICK if quick else FULL)
    p = get_preset(preset) if isinstance(preset, str) else preset
    blur = preset_blur(p.blur)
    get_interface(interface)
    from vlmsearch.vlm.query import BACKENDS

    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    say = on_stage or (lambda _line: None)
    n_trials = trials or size.trials
    out = Path(out)
    limits = ClientLimits(concurrency, rpm, tpm)
    spec = BackendSpec(  # "embedded", the default, leaves the kind to the preset's backend
        kind=None if backend == "embedded" else backend,
        model=model,
        base_url=base_url,
        capabilities=capabilities,
    ).for_preset(p)
    be = build_backend(spec, limits)  # a bad model or URL fails before the folder exists
    # every argument of the last stage too, before the first stage spends a query
    make_executor(executor, workers=workers, concurrency=concurrency)
    n_blocks = check_blocks(blocks)
    check_seeds(seed, n_trials * (n_blocks + 1))
    check_single_robot(p)
    check_runs([p], PAPER_CONDITIONS, seed=seed, interface=interface)
    with study_lock(out):  # also makes the folder
        if not is_local(be):  # remote answers cost money: keep every one in a response cache
            spec = dataclasses.replace(spec, cache_path=str(out / "responses.sqlite"))
            be = build_backend(spec, limits)
        names = parse_interfaces("all")
        targets = make_study_targets(
            size.interface_targets,
            p.world.vocabulary,
            seed=seed,
            blur=blur,
            image_size=p.world.image_size,
            appearance_jitter=p.world.appearance_jitter,
            world_engine=p.world.engine,
        )
        if confirm is not None:
            confirm(
                ReproducePlan(
                    backend=be,
                    spec=spec,
                    interface=interface,
                    interface_plan=plan_study(be, names, targets),
                    search_trials=n_trials * len(PAPER_CONDITIONS) * (n_blocks + 1),
                )
            )

        t0 = time.perf_counter()
        say(f"[1/3] calibration ({interface}, {size.calibration_targets} targets)")
        cal = run_calibration(
            be,
            interface,
            n_targets=size.calibration_targets,
            vocabulary=p.world.vocabulary,
            seed=seed,
            blur=blur,
            image_size=p.world.image_size,
            appearance_jitter=p.world.appearance_jitter,
            world_engine=p.world.engine,
            progress=progress,
            preset=p,
            workers=concurrency,
        )
        cal_path = out / "calibration.json"
        cal.save(cal_path)
        t_cal = time.perf_counter() - t0

        say(f"[2/3] interface study ({len(names)} interfaces, {size.interface_targets} targets)")
        t1 = time.perf_counter()
        istudy = run_interface_study(
            be,
            names,
            targets,
            seed=seed,
            n_boot=size.n_boot,
            progress=progress,
            out=out / "interface",
            preset=p,
            workers=concurrency,
        )
        t_if = time.perf_counter() - t1

        say(f"[3/3] search study ({len(PAPER_CONDITIONS)} conditions x {n_trials} trials)")
        t2 = time.perf_counter()
        fitted = cal.observation_model.to_dict()

        def search(folder: Path, first_seed: int) -> SearchStudyResult:
            """The paper's search study on seeds first_seed.. (the run's own or a block)."""
            return run_search_study(
                p,
                PAPER_CONDITIONS,
                folder,
                trials=n_trials,
                seed=first_seed,
                interface=interface,
                backend=spec,
                calibration=fitted,
                calibration_path=str(cal_path),
                executor=executor,
                workers=workers,
                progress=progress,
                concurrency=concurrency,
                rpm=rpm,
                tpm=tpm,
            )

        res = search(out / "search", seed)
        held: list[SearchStudyResult] = []
        for b in range(1, n_blocks + 1):
            first = block_seed(seed, b, n_trials)
            say(f"[3/3] held-out block {b} of {n_blocks} (seeds {first}–{first + n_trials - 1})")
            held.append(search(out / "blocks" / f"block{b}", first))
        fidelity = None
        if held:
            per_block = {0: res.trials, **{b: h.trials for b, h in enumerate(held, 1)}}
            fidelity = fidelity_frame(per_block)
            atomic_write_text(out / "fidelity.csv", fidelity.to_csv(index=False))
        t_search = time.perf_counter() - t2
        every_summary = pd.concat([res.summary, *(h.summary for h in held)], ignore_index=True)
        usage = usage_line(every_summary, getattr(be, "capabilities", None))  # all blocks

        report_path = out / "report.md"
        write_report(
            report_path,
            interface_metrics=istudy.metrics,
            search_summary=res.summary,
            search_trials=res.trials,
            paired_tests=paired_tests(res.trials, PAPER_CONDITIONS, p.search.t_max),
            figures={
                "interfaces": "interface/interfaces.png",
                "reliability": "interface/reliability.png",
                "outcomes": "search/outcomes.png",
                "beta_trend": "search/beta_trend.png",
            },
            settings=_settings(
                p,
                backend=f"{getattr(be, 'name', backend)} ({getattr(be, 'model', model)})",
                size=size,
                interface=interface,
                n_trials=n_trials,
                seed=seed,
                usage=usage,
                wall=(t_cal, t_if, t_search),
                blocks=n_blocks,
            ),
            calibration_summary=calibration_summary(
                cal, n_targets=size.calibration_targets, interface=interface
            ),
            fidelity=None if fidelity is None else fidelity_lines(fidelity),
        )
        return ReproduceResult(
            out=out,
            report_path=report_path,
            calibration_path=cal_path,
            calibration=cal,
            interface_study=istudy,
            search_study=res,
            usage=usage,
            timings={
                "calibration": t_cal,
                "interface_study": t_if,
                "search_study": t_search,
                "total": time.perf_counter() - t0,
            },
            blocks=tuple(held),
            fidelity=fidelity,
        )


def preset_overrides(p: Preset) -> list[str]:
    """``SECTION.FIELD=value`` of each field where `p` differs from the preset it is named after."""
    try:  # every section (to_dict leaves out the team, backend and planner at defaults)
        base = dataclasses.asdict(get_preset(p.name))
    except ConfigError:
        return []
    out = []
    for section, values in p.to_dict().items():
        if isinstance(values, dict):
            out += [f"{section}.{k}={v}" for k, v in values.items() if base[section].get(k) != v]
        elif base.get(section) != values:
            out.append(f"{section}={values}")
    return out


def _settings(
    p: Preset,
    *,
    backend: str,
    size: ReproduceSize,
    interface: str,
    n_trials: int,
    seed: int,
    usage: str,
    wall: tuple[float, float, float],
    blocks: int = 0,
) -> dict[str, Any]:
    """The report's settings lines: what ran, on what, and how long each stage took."""
    t_cal, t_if, t_search = wall
    if size == QUICK:
        mode = "quick"
    elif size == FULL:
        mode = "full (paper sizes)"
    else:
        mode = (
            f"custom ({size.calibration_targets} calibration targets, "
            f"{size.interface_targets} interface-study targets, {size.n_boot} resamples)"
        )
    overrides = preset_overrides(p)
    return {
        "vlmsearch": package_version(),
        "backend": backend,
        "mode": mode,
        "preset": f"{p.name} ({p.world.width}x{p.world.height}, N={p.world.n_candidates}, "
        f"H={p.search.horizon}, η={p.search.eta}, T_max={p.search.t_max}, "
        f"FOV radius {p.sensor.radius}, p_d={p.sensor.p_detect}, "
        f"p_fa={p.sensor.p_false_alarm}, blur U[{p.blur.low}, {p.blur.high}])",
        **({"preset overrides (--set)": ", ".join(overrides)} if overrides else {}),
        "search interface": interface,
        "trials per condition": n_trials,
        "seed": seed,
        **(
            {
                "held-out seed blocks": f"{blocks} of {n_trials} seeds (seeds "
                f"{seed + n_trials}–{seed + (blocks + 1) * n_trials - 1})"
            }
            if blocks
            else {}
        ),
        ("search-study VLM usage" + (" (and the held-out blocks)" if blocks else "")): (
            usage.removeprefix("VLM usage: ")
        ),
        "wall time": f"calibration {t_cal:.1f} s, interface study {t_if:.1f} s, "
        f"search study {t_search:.1f} s" + (" (with the held-out blocks)" if blocks else ""),
    }
