"""The team study (issue 16): K robots × sharing mode × planning, on paired seeds.

Every condition runs the same seeds (the same worlds, the same views per object as far as
the paths allow). K = 1 is one condition — today's single-robot episode, whatever the
sharing and planning — and is the first point of every curve. Per trial: team steps to
resolution (the declaration; ``search.t_max`` when the team never reaches η), robot-steps
(K · steps), VLM queries, redundant queries (about a candidate another robot's belief had
ruled out), convergence and correctness. Means carry 95 % bootstrap intervals over trials;
coordinated vs independent robot-steps are also compared paired by seed.

A study of the one engine (`study.engine`): each condition is a cell of ``team.*``
overrides and each planner a condition. Outputs (`run_team_study`): ``trials.csv`` (what
the seeds determine), ``timing.csv`` (the wall clock), ``summary.csv``, ``paired.csv``,
``team_study.png`` (time to resolution and VLM queries against K), ``config.json`` and the
trial log ``trials.jsonl`` it resumes from.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.config import Preset, TeamConfig
from vlmsearch.errors import ConfigError, VlmsearchError
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition, parse_conditions
from vlmsearch.study.engine import StudySpec, run_study
from vlmsearch.study.stats import bootstrap_mean_ci
from vlmsearch.study.store import normalise_preset
from vlmsearch.util import atomic_write, atomic_write_text

__all__ = [
    "TEAM_TIMING_FIELDS",
    "TEAM_TRIAL_FIELDS",
    "TeamCondition",
    "read_trials",
    "run_team_study",
    "team_conditions",
    "team_spec",
    "write_team_report",
]

#: trials.csv: what the seeds determine (``condition`` follows ``planning`` when the study
#: compares several planners).
TEAM_TRIAL_FIELDS = (
    "robots", "sharing", "planning", "seed", "converged", "correct", "steps", "robot_steps",
    "vlm_queries", "failed_queries", "redundant_queries", "declared_by",
)  # fmt: skip
#: timing.csv: what measures the machine and the VLM service (as the search study's).
TEAM_TIMING_FIELDS = (
    "robots", "sharing", "planning", "seed", "plan_ms_median", "plan_ms_max", "wall_s",
    "vlm_requests", "prompt_tokens", "completion_tokens", "vlm_retries", "vlm_wait_s",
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

    @property
    def cell(self) -> tuple[tuple[str, str], ...]:
        """The condition as preset overrides (a cell of the study)."""
        return (
            ("team.robots", str(self.robots)),
            ("team.sharing", self.sharing),
            ("team.planning", self.planning),
        )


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


def _csv(rows: list[dict[str, Any]], fields: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _mode(t: dict[str, Any]) -> tuple[Any, ...]:
    """A trial's condition: K, sharing, planning (and its planner when there are several)."""
    return (t["robots"], t["sharing"], t["planning"], t.get("condition"))


def _boot(x: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean, 1000 resamples (NaN under 2 trials)."""
    return bootstrap_mean_ci(x, rng, n_boot=1000, min_n=2)


def summarize(trials: list[dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """Per condition: n, convergence, accuracy, mean (95 % CI) steps, robot-steps, queries."""
    rng = np.random.default_rng(seed)
    out = []
    for k in dict.fromkeys(_mode(t) for t in trials):
        rows = [t for t in trials if _mode(t) == k]
        row: dict[str, Any] = {"robots": k[0], "sharing": k[1], "planning": k[2]}
        if k[3] is not None:
            row["condition"] = k[3]
        row["n"] = len(rows)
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
    by = {(t["robots"], t["sharing"], t["planning"], t.get("condition"), t["seed"]): t
          for t in trials}  # fmt: skip
    out = []
    groups = dict.fromkeys((t["robots"], t["sharing"], t.get("condition")) for t in trials
                           if t["robots"] > 1)  # fmt: skip
    for k, s, c in groups:
        seeds = [
            sd for (kk, ss, pp, cc, sd) in by if (kk, ss, pp, cc) == (k, s, "coordinated", c)
            and (k, s, "independent", c, sd) in by
        ]  # fmt: skip
        if not seeds:
            continue
        row: dict[str, Any] = {"robots": k, "sharing": s}
        if c is not None:
            row["condition"] = c
        row["n"] = len(seeds)
        for m in ("robot_steps", "vlm_queries"):
            d = np.array(
                [
                    by[(k, s, "coordinated", c, sd)][m] - by[(k, s, "independent", c, sd)][m]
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
    if axes[0].get_legend_handles_labels()[0]:  # a study of one group has no lines to name
        axes[0].legend(fontsize=8)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    return path


def team_spec(
    preset: Preset,
    conds: Sequence[TeamCondition],
    seeds: Sequence[int],
    planners: Sequence[Condition],
    backend: BackendSpec,
    *,
    robots: Sequence[int],
    sharings: Sequence[str],
    plannings: Sequence[str],
) -> StudySpec:
    """The team study as data: its conditions are cells (``team.*`` overrides) x planners."""
    record = {
        "robots": [int(k) for k in robots],
        "sharings": list(sharings),
        "plannings": list(plannings),
        "seeds": list(seeds),
        "backend": backend.for_preset(preset).identity(),
        "conditions": [asdict(c) for c in planners],
    }
    return StudySpec(
        kind="team",
        preset=preset,
        conditions=tuple(planners),
        cells=tuple(c.cell for c in conds),
        seeds=tuple(seeds),
        backend=backend,
        teams=True,
        record=record,
        normalise=_normalise_config,
    )


def run_team_study(
    preset: Preset,
    out: Path,
    *,
    robots: Sequence[int] = (1, 2, 3, 4),
    sharings: Sequence[str] = ("full", "none", "periodic:5"),
    plannings: Sequence[str] = ("coordinated", "independent"),
    seeds: Sequence[int] = tuple(range(20)),
    conditions: Sequence[Condition] | str = "eig",
    backend: BackendSpec | None = None,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    concurrency: int = 1,
    save_traces: bool = False,
    progress: bool | Callable[[TeamCondition], object] = False,
) -> list[dict[str, Any]]:
    """Run (or resume) every condition on the same seeds; write the tables and the figure.

    A study of the one engine (`study.engine.run_study`): each team condition is a cell
    (``team.robots``, ``team.sharing``, ``team.planning``) and each of `conditions` (the
    planners, default ``eig``: claim-aware EIG for a team) runs in every cell on `seeds`.
    The folder holds one team study (config.json, ``study: team``), one run at a time,
    each finished trial is appended to ``trials.jsonl``, so a run killed at any point
    resumes where it stopped, and only with the same arguments. A callable `progress` is
    told each condition once its trials are in.
    """
    conds = team_conditions(robots, sharings, plannings)
    if not list(seeds):
        raise ConfigError("the team study needs at least one seed")
    planners = parse_conditions(conditions) if isinstance(conditions, str) else list(conditions)
    if backend is not None and not isinstance(backend, BackendSpec):
        raise ConfigError("the team study takes a BackendSpec (the preset's `vlm` section)")
    spec = team_spec(preset, conds, list(seeds), planners, backend or BackendSpec(),
                     robots=robots, sharings=sharings, plannings=plannings)  # fmt: skip
    several = len(planners) > 1
    run = run_study(
        spec, out, lambda o, recs: write_trials(o, _rows(recs, several), several),
        executor=executor, workers=workers, address=address, concurrency=concurrency,
        save_traces=save_traces, progress=progress is True, desc="team study",
    )  # fmt: skip
    if callable(progress):
        for c in conds:
            progress(c)
    return write_team_report(_rows(run.records, several), run.out_dir)


def _rows(records: list[dict[str, Any]], several: bool) -> list[dict[str, Any]]:
    """Engine records as team trials (``condition`` kept only when it tells planners apart)."""
    keep = dict.fromkeys(
        [*TEAM_TRIAL_FIELDS, *TEAM_TIMING_FIELDS, *(("condition",) if several else ())]
    )
    return [{k: r[k] for k in keep} for r in records]


def write_trials(out: Path, trials: list[dict[str, Any]], several: bool = False) -> None:
    """trials.csv (what the seeds determine) and timing.csv (what measures the machine)."""
    fields = list(TEAM_TRIAL_FIELDS)
    if several:
        fields.insert(fields.index("planning") + 1, "condition")
    atomic_write_text(Path(out) / "trials.csv", _csv(trials, fields))
    atomic_write_text(Path(out) / "timing.csv", _csv(trials, TEAM_TIMING_FIELDS))


def _normalise_config(old: dict[str, Any]) -> dict[str, Any]:
    """A team study's config.json written before it had ``study``, ``backend`` or ``conditions``.

    Those runs used the preset's embedded VLM, so the VLM they ran is the one the stored
    preset names, and the planner ``eig``; a folder of any other kind is left as it is.
    """
    old = normalise_preset(old)
    if "sharings" in old and "conditions" not in old:  # the planner was always eig
        eig = json.loads(json.dumps([asdict(c) for c in parse_conditions("eig")]))
        old = {**old, "conditions": eig}
    if "study" in old or "sharings" not in old or not isinstance(old.get("preset"), dict):
        return old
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
            if "plan_ms_median" in r:  # trials.csv before the timings moved to timing.csv
                row["plan_ms_median"] = float(r["plan_ms_median"])
            out.append(row)
    return out


def write_team_report(trials: list[dict[str, Any]], out: Path) -> list[dict[str, Any]]:
    """Write trials.csv, timing.csv, summary.csv, paired.csv and the figure; the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_trials(out, trials, any("condition" in t for t in trials))
    summ = summarize(trials)
    atomic_write_text(out / "summary.csv", _csv(summ, list(summ[0])))
    pair = paired(trials)
    if pair:
        atomic_write_text(out / "paired.csv", _csv(pair, list(pair[0])))
    plot_team_study(summ, out / "team_study.png")
    return summ
