"""The team study (issue 16): K robots × sharing mode × planning, on paired seeds.

Every condition runs the same seeds (the same worlds, the same views per object as far as
the paths allow). K = 1 is one condition — today's single-robot episode, whatever the
sharing and planning — and is the first point of every curve. Per trial: team steps to
resolution (the declaration; ``search.t_max`` when the team never reaches η), robot-steps
(K · steps), VLM queries, redundant queries (about a candidate another robot's belief had
ruled out), convergence and correctness. Means carry 95 % bootstrap intervals over trials;
coordinated vs independent robot-steps are also compared paired by seed.

Outputs (`run_team_study`): ``trials.csv``, ``summary.csv``, ``paired.csv``,
``team_study.png`` (time to resolution and VLM queries against K), ``config.json`` and the
trial log ``trials.jsonl`` it resumes from (`study.store`, as every study).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.config import Preset, TeamConfig
from vlmsearch.errors import ConfigError, VlmsearchError
from vlmsearch.study.search_study import SEED_MAX
from vlmsearch.study.store import (
    TrialLog,
    check_or_write_config,
    normalise_preset,
    study_lock,
)
from vlmsearch.util import atomic_write, atomic_write_text, package_version

__all__ = [
    "TRIAL_FIELDS",
    "TeamCondition",
    "read_trials",
    "run_team_study",
    "team_conditions",
    "write_report",
]

TRIAL_FIELDS = (
    "robots", "sharing", "planning", "seed", "converged", "correct", "steps", "robot_steps",
    "vlm_queries", "failed_queries", "redundant_queries", "declared_by", "plan_ms_median",
)  # fmt: skip


@dataclass(frozen=True)
class TeamCondition:
    robots: int
    sharing: str
    planning: str

    @property
    def label(self) -> str:
        if self.robots == 1:
            return "K=1 (single robot)"
        return f"K={self.robots} {self.sharing} {self.planning}"


def team_conditions(
    robots: Sequence[int], sharings: Sequence[str], plannings: Sequence[str]
) -> list[TeamCondition]:
    """The study's conditions (K = 1 once); every spec checked (ConfigError) up front."""
    out: list[TeamCondition] = []
    for k in robots:
        if k == 1:
            TeamConfig(robots=1)
            out.append(TeamCondition(1, "full", "coordinated"))
            continue
        for s in sharings:
            for p in plannings:
                TeamConfig(robots=k, sharing=s, planning=p)  # validates
                out.append(TeamCondition(int(k), s, p))
    if not out:
        raise ConfigError("the team study needs at least one condition")
    return out


def _trial(preset: Preset, cond: TeamCondition, seed: int, backend: Any) -> dict[str, Any]:
    from vlmsearch.episode import run_episode

    p = preset.with_overrides(
        team={"robots": cond.robots, "sharing": cond.sharing, "planning": cond.planning}
    )
    r = run_episode(p, "eig", {}, seed, backend=backend)
    d = r.to_dict()
    return {k: d[k] for k in TRIAL_FIELDS} | {"sharing": cond.sharing, "planning": cond.planning}


def _boot(x: np.ndarray, rng: np.random.Generator, n: int = 1000) -> tuple[float, float]:
    if len(x) < 2:
        return (float("nan"), float("nan"))
    means = x[rng.integers(0, len(x), (n, len(x)))].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def _csv(rows: list[dict[str, Any]], fields: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def summarize(trials: list[dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """Per condition: n, convergence, accuracy, mean (95 % CI) steps, robot-steps, queries."""
    rng = np.random.default_rng(seed)
    keys = list(dict.fromkeys((t["robots"], t["sharing"], t["planning"]) for t in trials))
    out = []
    for k in keys:
        rows = [t for t in trials if (t["robots"], t["sharing"], t["planning"]) == k]
        row: dict[str, Any] = {"robots": k[0], "sharing": k[1], "planning": k[2], "n": len(rows)}
        row["convergence"] = float(np.mean([t["converged"] for t in rows]))
        row["accuracy"] = float(np.mean([t["correct"] for t in rows]))
        for m in ("steps", "robot_steps", "vlm_queries", "redundant_queries"):
            x = np.array([t[m] for t in rows], dtype=float)
            lo, hi = _boot(x, rng)
            row[m] = round(float(x.mean()), 3)
            row[f"{m}_lo"], row[f"{m}_hi"] = round(lo, 3), round(hi, 3)
        row["steps_median"] = float(np.median([t["steps"] for t in rows]))
        out.append(row)
    return out


def paired(trials: list[dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """Coordinated minus independent robot-steps (and queries), paired by seed, per K/sharing."""
    rng = np.random.default_rng(seed)
    by = {(t["robots"], t["sharing"], t["planning"], t["seed"]): t for t in trials}
    out = []
    for k, s in dict.fromkeys((t["robots"], t["sharing"]) for t in trials if t["robots"] > 1):
        seeds = [
            sd for (kk, ss, pp, sd) in by if (kk, ss, pp) == (k, s, "coordinated")
            and (k, s, "independent", sd) in by
        ]  # fmt: skip
        if not seeds:
            continue
        row: dict[str, Any] = {"robots": k, "sharing": s, "n": len(seeds)}
        for m in ("robot_steps", "vlm_queries"):
            d = np.array(
                [
                    by[(k, s, "coordinated", sd)][m] - by[(k, s, "independent", sd)][m]
                    for sd in seeds
                ],
                dtype=float,
            )
            lo, hi = _boot(d, rng)
            row[f"d_{m}"], row[f"d_{m}_lo"], row[f"d_{m}_hi"] = (
                round(float(d.mean()), 3), round(lo, 3), round(hi, 3),
            )  # fmt: skip
        out.append(row)
    return out


def plot_team_study(summary: list[dict[str, Any]], path: Path) -> Path:
    """Time to resolution (team steps) and VLM queries against K, one line per mode."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), dpi=120, layout="constrained")
    axes = fig.subplots(1, 2)
    single = [r for r in summary if r["robots"] == 1]
    modes = list(dict.fromkeys((r["sharing"], r["planning"]) for r in summary if r["robots"] > 1))
    styles = {"coordinated": "-", "independent": "--"}
    colours = {"full": "#1f5fa8", "none": "#d62728"}
    for ax, m, title in (
        (axes[0], "steps", "time to resolution (team steps)"),
        (axes[1], "vlm_queries", "VLM queries per episode"),
    ):
        for sh, pl in modes:
            rows = single + [r for r in summary if (r["sharing"], r["planning"]) == (sh, pl)]
            rows = sorted((r for r in rows), key=lambda r: r["robots"])
            k = [r["robots"] for r in rows]
            y = np.array([r[m] for r in rows])
            err = np.array(
                [[r[m] - r[f"{m}_lo"] for r in rows], [r[f"{m}_hi"] - r[m] for r in rows]]
            )
            ax.errorbar(
                k, y, yerr=np.nan_to_num(err), capsize=3, linestyle=styles.get(pl, ":"),
                color=colours.get(sh, "#3a9a48"), marker="o", label=f"{sh}, {pl}",
            )  # fmt: skip
        ax.set_xlabel("robots K")
        ax.set_title(title)
        ax.set_xticks(sorted({r["robots"] for r in summary}))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    return path


def run_team_study(
    preset: Preset,
    out: Path,
    *,
    robots: Sequence[int] = (1, 2, 3, 4),
    sharings: Sequence[str] = ("full", "none", "periodic:5"),
    plannings: Sequence[str] = ("coordinated", "independent"),
    seeds: Sequence[int] = tuple(range(20)),
    backend: Any = None,
    progress: Any = None,
) -> list[dict[str, Any]]:
    """Run (or resume) every condition on the same seeds; write the tables and the figure.

    Like every study (`study.store`): the folder holds one team study (config.json,
    ``study: team``), one run at a time (`study_lock`), each finished trial is appended to
    ``trials.jsonl``, so a run killed at any point resumes where it stopped, and only with
    the same arguments (preset, K, sharing, planning, seeds, VLM). Every argument and every
    K's episode start are checked before the first file is written.
    """
    from vlmsearch.episode import check_episode

    conds = team_conditions(robots, sharings, plannings)
    seeds = [_seed(s) for s in seeds]
    if not seeds:
        raise ConfigError("the team study needs at least one seed")
    for k in dict.fromkeys(int(k) for k in robots):  # K against the grid, and each K's start
        check_episode(preset.with_overrides(team={"robots": k}), "eig", {}, seeds[0])
    if backend is None:  # the preset's VLM (its `vlm` section), as the search study
        from vlmsearch.study.backends import BackendSpec, build_backend

        spec = BackendSpec().for_preset(preset)
        backend, identity = build_backend(spec), spec.identity()
    else:  # a backend object from the library: its declared model is what we can record
        identity = {"object": type(backend).__name__, "model": getattr(backend, "model", None)}
    out = Path(out)
    config = {
        "study": "team",
        "preset": preset.to_dict(),
        "robots": [int(k) for k in robots],
        "sharings": list(sharings),
        "plannings": list(plannings),
        "seeds": seeds,
        "backend": identity,
        "package_version": package_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    keys = ("study", "preset", "robots", "sharings", "plannings", "seeds", "backend")
    with study_lock(out):
        check_or_write_config(out, config, key_fields=keys, normalise=_normalise_config)
        log = TrialLog(out / "trials.jsonl", _KEY, required=TRIAL_FIELDS)
        for cond in conds:  # trials.csv grows by one condition at a time
            for s in seeds:
                if (cond.robots, cond.sharing, cond.planning, s) not in log:
                    log.append(_trial(preset, cond, s, backend))
            atomic_write_text(out / "trials.csv", _csv(_ordered(log, conds, seeds), TRIAL_FIELDS))
            if progress is not None:
                progress(cond)
        return write_report(_ordered(log, conds, seeds), out)


#: A trial's key in the log: its condition and seed.
_KEY = ("robots", "sharing", "planning", "seed")


def _seed(s: Any) -> int:
    if isinstance(s, bool) or not isinstance(s, int | np.integer) or not 0 <= s <= SEED_MAX:
        raise ConfigError(f"a seed must be an integer in [0, {SEED_MAX}], got {s!r}")
    return int(s)


def _ordered(
    log: TrialLog, conds: Sequence[TeamCondition], seeds: Sequence[int]
) -> list[dict[str, Any]]:
    """The logged trials in condition, then seed order (whatever order they finished in)."""
    by = {tuple(r[k] for k in _KEY): r for r in log.records()}
    rows = [by.get((c.robots, c.sharing, c.planning, s)) for c in conds for s in seeds]
    return [{k: r[k] for k in TRIAL_FIELDS} for r in rows if r is not None]


def _normalise_config(old: dict[str, Any]) -> dict[str, Any]:
    """A team study's config.json written before it had ``study`` and ``backend``.

    Those runs used the preset's embedded VLM, so the VLM they ran is the one the stored
    preset names; a folder of any other kind is left as it is (and differs).
    """
    old = normalise_preset(old)
    if "study" in old or "sharings" not in old or not isinstance(old.get("preset"), dict):
        return old
    from vlmsearch.study.backends import BackendSpec

    try:
        identity = BackendSpec().for_preset(Preset.from_dict(old["preset"])).identity()
    except VlmsearchError:
        return old
    return {**old, "study": "team", "backend": old.get("backend", identity)}


def read_trials(path: Path) -> list[dict[str, Any]]:
    """Trials back from one or more ``trials.csv`` (typed as `run_team_study` wrote them)."""
    out = []
    with Path(path).open(encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            for k in ("robots", "seed", "steps", "robot_steps", "vlm_queries", "failed_queries",
                      "redundant_queries"):  # fmt: skip
                row[k] = int(r[k])
            row["converged"] = r["converged"] == "True"
            row["correct"] = r["correct"] == "True"
            row["declared_by"] = None if r["declared_by"] == "" else int(r["declared_by"])
            row["plan_ms_median"] = float(r["plan_ms_median"])
            out.append(row)
    return out


def write_report(trials: list[dict[str, Any]], out: Path) -> list[dict[str, Any]]:
    """Write trials.csv, summary.csv, paired.csv and the figure under `out`; the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "trials.csv", _csv(trials, TRIAL_FIELDS))
    summ = summarize(trials)
    atomic_write_text(out / "summary.csv", _csv(summ, list(summ[0])))
    pair = paired(trials)
    if pair:
        atomic_write_text(out / "paired.csv", _csv(pair, list(pair[0])))
    plot_team_study(summ, out / "team_study.png")
    return summ
