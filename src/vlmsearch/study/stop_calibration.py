"""Calibrating the risk-controlled stopping rule on episodes (`vlmsearch study calibrate-stop`).

Calibration episodes run the preset, planner, VLM and observation model of the study to
be controlled, on seeds `CALIBRATION_SEED_BASE` + i — disjoint from every study seed
(studies use seed + i with small seeds) — to a threshold above every λ of the grid, and
record per step the posterior's max π and whether declaring its argmax would be right.
`planning.stopping.select_threshold` then picks λ̂ by Learn-then-Test; the result is a
versioned JSON file, validated on load, that `search-study --stop risk:EPS
--stop-calibration FILE` turns into the rule ``risk:eps=EPS:lam=λ̂``. With a folder the
episodes are a study of the engine (`engine.run_study`, kind ``calibrate-stop``; the CLI's
``F.study/`` beside ``F.json``, `study_folder`): lock, kind check, a trial log holding each
episode's trajectory, resume after a kill.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError, VlmsearchError
from vlmsearch.planning.stopping import (
    DEFAULT_LAMBDAS,
    min_episodes_to_certify,
    select_threshold,
)
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition
from vlmsearch.study.executors import make_executor
from vlmsearch.study.store import identity
from vlmsearch.study.trial import TrialTask, run_trial
from vlmsearch.util import atomic_write_json, package_version, read_json_file

__all__ = [
    "CALIBRATION_SEED_BASE",
    "STOP_FORMAT",
    "StopCalibration",
    "StopCalibrationError",
    "load_stop_calibration",
    "run_stop_calibration",
    "stop_trajectories",
    "study_folder",
]

STOP_FORMAT = "vlmsearch.stop-calibration"
STOP_FORMAT_VERSION = 1
#: Calibration episode i uses seed CALIBRATION_SEED_BASE + i (studies use small seeds).
CALIBRATION_SEED_BASE = 1_000_000
#: Calibration episodes run until max π reaches this (above every λ of the grid) or T_max.
RUN_TO = 0.99999


class StopCalibrationError(VlmsearchError, ValueError):
    """A stop-calibration file is missing, corrupt, or made for another setting."""


@dataclass(frozen=True)
class StopCalibration:
    """λ̂ and its evidence, with the setting it is valid for."""

    eps: float
    delta: float
    lam: float
    setting: Mapping[str, Any]
    evidence: Mapping[str, Any]

    @property
    def spec(self) -> str:
        """The ``search.stop`` spec this calibration certifies."""
        return f"risk:eps={self.eps:g}:lam={self.lam:.6g}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": STOP_FORMAT,
            "format_version": STOP_FORMAT_VERSION,
            "eps": self.eps,
            "delta": self.delta,
            "lam": self.lam,
            "setting": dict(self.setting),
            "evidence": dict(self.evidence),
        }

    def save(self, path: Path | str) -> None:
        atomic_write_json(Path(path), self.to_dict())


def setting_of(
    preset: Preset, condition: Condition, interface: str, backend: BackendSpec, model: Any
) -> dict[str, Any]:
    """What a stop calibration is valid for: preset (minus the stop rule and the trial
    count, `store.identity`), planner, VLM.

    The VLM is `backend` with `preset`'s `vlm` section (`BackendSpec.for_preset`), the one
    the episodes run, recorded by its `BackendSpec.identity`: a certificate computed for
    other VLM constants never matches.
    """
    p = dataclasses.replace(preset, search=dataclasses.replace(preset.search, stop=None))
    digest = (
        None
        if model is None
        else hashlib.sha256(json.dumps(model, sort_keys=True).encode()).hexdigest()[:16]
    )
    return {
        "preset": identity({"preset": p.to_dict()})["preset"],  # any trial count
        "planner": condition.spec,
        "interface": interface,
        "backend": backend.for_preset(preset).identity(),
        "observation_model": digest,
    }


def study_folder(out: Path | str) -> Path:
    """The study folder of a certificate file: ``F.study/`` beside ``F.json``."""
    p = Path(out)
    return p.with_name(f"{p.stem}.study")


def stop_trajectories(
    preset: Preset,
    condition: Condition,
    *,
    episodes: int,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    observation_model: dict[str, Any] | None = None,
    executor: str = "local",
    workers: int | None = None,
    concurrency: int = 1,
    trace_dir: str | None = None,
    out: Path | str | None = None,
    progress: bool = False,
) -> tuple[list[list[float]], list[list[bool]]]:
    """Run the calibration episodes: per episode, max π and correctness after every step
    (`concurrency` episodes in flight per process).

    With `out` (a folder) they run on the study engine (`engine.run_study`, kind
    ``calibrate-stop``): its lock, kind and same-arguments check, and a trial log a run
    killed at any point resumes from (the trajectories are in the log); `trace_dir` then
    only asks for traces, written to ``out/traces/``. Without `out` the same trials run in
    memory, with `trace_dir` a folder for one trace per episode. ε and δ are not the
    episodes' identity: one folder serves every ε.
    """
    from vlmsearch.study.concurrency import ClientLimits

    interface = interface or preset.search.interface
    backend = (backend or BackendSpec()).for_preset(preset)  # the VLM the study runs
    run = dataclasses.replace(
        preset, search=dataclasses.replace(preset.search, stop=f"threshold:{RUN_TO}")
    )
    if out is not None:
        logged = _on_engine(run, condition, episodes, interface, backend, observation_model,
                             Path(out), executor=executor, workers=workers,
                             concurrency=concurrency, save_traces=trace_dir is not None,
                             progress=progress)  # fmt: skip
        return [r["max_pi"] for r in logged], [r["top_correct"] for r in logged]
    tasks = [  # the one trial of every study, asked for its trajectory
        TrialTask(
            preset=run.to_dict(),
            condition=condition,
            trial=i,
            seed=CALIBRATION_SEED_BASE + i,
            interface=interface,
            backend=backend,
            observation_model=observation_model,
            trace_dir=trace_dir,
            client=ClientLimits(concurrency),
            trajectory=True,
        )
        for i in range(episodes)
    ]
    results: list[Any] = [None] * len(tasks)
    ex = make_executor(executor, workers=workers, concurrency=concurrency)
    for idx, rec in ex.run(run_trial, tasks):
        results[idx] = rec
    return [r["max_pi"] for r in results], [r["top_correct"] for r in results]


def _on_engine(
    run: Preset,
    condition: Condition,
    episodes: int,
    interface: str,
    backend: BackendSpec,
    observation_model: dict[str, Any] | None,
    out: Path,
    **engine: Any,
) -> list[dict[str, Any]]:
    """The calibration episodes as a study of the engine in `out`: one condition, trial i
    on seed `CALIBRATION_SEED_BASE` + i; their records in trial order."""
    from vlmsearch.study.engine import StudySpec, run_study

    record = {
        "condition": dataclasses.asdict(condition),
        "episodes": episodes,
        "seed": CALIBRATION_SEED_BASE,
        "interface": interface,
        "backend": backend.to_dict(),
        "observation_model": observation_model,
    }
    spec = StudySpec(
        kind="calibrate-stop",
        preset=run,
        conditions=(condition,),
        trials=episodes,
        seed=CALIBRATION_SEED_BASE,
        interface=interface,
        backend=backend,
        calibration=observation_model,
        teams=True,  # as before: the episodes run whatever team the preset has
        trajectory=True,
        record=record,
    )
    done = run_study(spec, out, lambda _out, _records: None, desc="calibration episodes",
                     **engine)  # fmt: skip
    return done.records


def run_stop_calibration(
    preset: Preset,
    condition: Condition,
    *,
    episodes: int,
    eps: float,
    delta: float,
    interface: str | None = None,
    backend: BackendSpec | None = None,
    observation_model: dict[str, Any] | None = None,
    executor: str = "local",
    workers: int | None = None,
    trajectories: tuple[list[list[float]], list[list[bool]]] | None = None,
    concurrency: int = 1,
    save_traces: str | None = None,
    out: Path | str | None = None,
    progress: bool = False,
) -> StopCalibration:
    """Run the calibration episodes and select λ̂ (raises a one-line error if none is certified).

    `trajectories` (from `stop_trajectories` with the same arguments) skips the episodes,
    so one set of calibration episodes serves several ε. With `out` (a folder, ``F.study/``
    beside the certificate ``F.json`` on the CLI: `study_folder`) the episodes run on the
    study engine there (`stop_trajectories`): a killed run resumes, a rerun for another ε
    or δ reuses them. `concurrency`, `save_traces` (a folder for one trace per episode; with
    `out`, any value writes them to ``out/traces/``) and `progress` change how the episodes
    run, never λ̂.
    """
    for name, v in (("eps", eps), ("delta", delta)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < 1:
            raise ConfigError(f"--{name} must be in (0, 1), got {v!r}")
        if not math.isfinite(v):
            raise ConfigError(f"--{name} must be a finite number")
    need = min_episodes_to_certify(eps, delta)
    if episodes < need:
        raise ConfigError(
            f"{episodes} calibration episodes cannot certify any threshold for eps={eps:g} at "
            f"delta={delta:g}: at least {need} must stop (all correct); use --episodes {4 * need} "
            "or more"
        )
    interface = interface or preset.search.interface
    backend = (backend or BackendSpec()).for_preset(preset)  # the VLM the study runs
    t0 = time.perf_counter()
    if trajectories is None:
        trajectories = stop_trajectories(
            preset, condition, episodes=episodes, interface=interface, backend=backend,
            observation_model=observation_model, executor=executor, workers=workers,
            concurrency=concurrency, trace_dir=save_traces, out=out, progress=progress,
        )  # fmt: skip
    pis, oks = trajectories
    if len(pis) != episodes:
        raise ConfigError(f"expected {episodes} calibration trajectories, got {len(pis)}")
    sel = select_threshold(pis, oks, eps, delta, DEFAULT_LAMBDAS.tolist())
    if sel.lam is None:
        top = max(sel.n_stop) if sel.n_stop else 0
        raise ConfigError(
            f"no threshold certified for eps={eps:g} at delta={delta:g} with {episodes} "
            f"episodes ({top} reach the strictest threshold; certifying needs at least {need} "
            "stopped episodes with almost no wrong declaration): use more --episodes or a "
            "larger --eps"
        )
    i = sel.lambdas.index(sel.lam)
    evidence = {
        "n_episodes": episodes,
        "seeds": [CALIBRATION_SEED_BASE, CALIBRATION_SEED_BASE + episodes - 1],
        "method": "Learn-then-Test, fixed-sequence, binomial tail p-values",
        "lambdas": list(sel.lambdas),
        "n_stop": list(sel.n_stop),
        "n_wrong": list(sel.n_wrong),
        "p_values": list(sel.p_values),
        "at_lam": {"n_stop": sel.n_stop[i], "n_wrong": sel.n_wrong[i], "p": sel.p_values[i]},
        "wall_s": time.perf_counter() - t0,
        "package_version": package_version(),
    }
    setting = setting_of(preset, condition, interface, backend, observation_model)
    return StopCalibration(float(eps), float(delta), float(sel.lam), setting, evidence)


def _finite(x: Any, what: str, where: str) -> float:
    try:
        ok = not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        ok = False
    if not ok:
        raise StopCalibrationError(f"{where}: {what} is not a finite number")
    return float(x)


def _vlm_diff(setting: Mapping[str, Any], expect: Mapping[str, Any]) -> str:
    """`` (VLM A, not B)`` when the two settings name different VLMs, else nothing."""

    def name(s: Mapping[str, Any]) -> Any:
        b = s.get("backend")
        return (
            b.get("declared_model") or b.get("model") or b.get("kind") if isinstance(b, dict) else b
        )

    a, b = name(setting), name(expect)
    return "" if a == b else f" (VLM {a}, not {b})"


def load_stop_calibration(
    path: Path | str, *, expect: Mapping[str, Any] | None = None
) -> StopCalibration:
    """Read and validate a stop-calibration file; with `expect`, its setting must match."""
    p = Path(path)
    data = read_json_file(p, "stop-calibration file", StopCalibrationError)
    if not isinstance(data, dict) or data.get("format") != STOP_FORMAT:
        raise StopCalibrationError(f"{p} is not a vlmsearch stop-calibration file")
    version = data.get("format_version")
    if type(version) is not int or version != STOP_FORMAT_VERSION:  # true == 1 in Python
        raise StopCalibrationError(f"{p}: unsupported version {data.get('format_version')!r}")
    eps = _finite(data.get("eps"), "eps", str(p))
    delta = _finite(data.get("delta"), "delta", str(p))
    lam = _finite(data.get("lam"), "lam", str(p))
    if not (0 < eps < 1 and 0 < delta < 1 and 0 < lam <= 1):
        raise StopCalibrationError(f"{p}: eps, delta or lam out of range")
    setting = data.get("setting")
    if not isinstance(setting, dict):
        raise StopCalibrationError(f"{p}: the setting is missing")
    evidence = data.get("evidence")
    evidence = {} if evidence is None else evidence  # absent or null: no evidence recorded
    if not isinstance(evidence, dict):
        raise StopCalibrationError(f"{p}: the evidence is not an object")
    if not isinstance(evidence.get("at_lam", {}), dict):
        raise StopCalibrationError(f"{p}: the evidence's at_lam is not an object")
    if expect is not None:
        # a certificate written before the trial count left the setting still matches
        have, want = identity(setting), identity(json.loads(json.dumps(dict(expect))))
        diff = [k for k in expect if have.get(k) != want.get(k)]
        if diff:
            raise StopCalibrationError(
                f"{p} was calibrated for another {', '.join(diff)}{_vlm_diff(setting, expect)}; "
                "run `vlmsearch study calibrate-stop` for this setting"
            )
    return StopCalibration(eps, delta, lam, setting, dict(evidence))
