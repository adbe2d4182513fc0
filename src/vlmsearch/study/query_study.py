"""The selective-querying study (issue #21): query policies x EIG weightings on paired seeds.

Each query policy (``search.query_policy``: ``every``, ``selective:tau=T``, ``budget:k=K``)
is a cell of one study (`study.engine.run_study`) over the five EIG weightings, its
search-study tables in ``OUT/policies/<policy>``, with the same seeds, so trial i of every arm
sees the same environment. Per (weighting, policy) the table reports VLM queries, tokens,
the estimated cost at GPT-4o-mini prices, convergence, correct declarations and time to
resolution, with 95 % Wilson intervals for rates and percentile bootstrap intervals for
means; differences from ``every`` are paired by trial.

**Cost** uses `vlm.pricing.price_for(model)` on the recorded tokens. The embedded VLM
estimates its prompt tokens with its own image size (`vlm.embedded.IMAGE_TOKENS` per
request); the estimate for `model` bills each request's image at
`vlm.pricing.image_prompt_tokens(model)` instead (2833 prompt tokens for gpt-4o-mini).

**Time to resolution** is the steps taken, non-converged trials counted at T_max (as the
search study's figure), so a policy that stalls pays for it there too.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.planning.query_policy import make_query_policy
from vlmsearch.study.backends import BackendSpec
from vlmsearch.study.conditions import Condition, parse_conditions
from vlmsearch.study.engine import StudySpec, run_study
from vlmsearch.study.search_study import write_tables
from vlmsearch.study.stats import bootstrap_interval, bootstrap_mean_ci, wilson_interval
from vlmsearch.study.store import atomic_write, atomic_write_text

__all__ = [
    "EIG_WEIGHTINGS",
    "PRICE_MODEL",
    "QUERY_POLICIES_STUDIED",
    "QueryStudyResult",
    "cost_usd",
    "policy_key",
    "query_spec",
    "run_query_study",
    "summarize_query_study",
    "target_check",
]

#: The policies the study compares, `every` (the reference) first: the issue's thresholds
#: and cap, then a lower threshold, and the thresholds with ``discover`` (docs/querying.md).
QUERY_POLICIES_STUDIED = (
    "every",
    "selective:tau=0.01",
    "selective:tau=0.03",
    "selective:tau=0.1",
    "budget:k=1",
    "selective:tau=0.003",
    "selective:tau=0.003:discover=true",
    "selective:tau=0.01:discover=true",
    "selective:tau=0.03:discover=true",
    "selective:tau=0.1:discover=true",
)
#: The paper's five EIG weightings (α, β).
EIG_WEIGHTINGS = (
    "eig:alpha=1:beta=0",
    "eig:alpha=0.75:beta=0.25",
    "eig:alpha=0.5:beta=0.5",
    "eig:alpha=0.25:beta=0.75",
    "eig:alpha=0:beta=1",
)
#: The model whose list prices the cost column uses.
PRICE_MODEL = "gpt-4o-mini"


@dataclass(frozen=True)
class QueryStudyResult:
    """Where the study wrote its files, every trial (with its policy) and the summary."""

    out_dir: Path
    trials: pd.DataFrame
    summary: pd.DataFrame
    figure: Path | None
    elapsed_s: float


def policy_key(spec: str) -> str:
    """Folder and table key of a policy spec: its canonical spec, ':' → '-' (``budget-k=1``)."""
    return make_query_policy(spec).spec.replace(":", "-")  # type: ignore[attr-defined]


def cost_usd(
    prompt_tokens: np.ndarray, completion_tokens: np.ndarray, requests: np.ndarray, model: str
) -> np.ndarray:
    """USD per trial at `model`'s list price, images re-billed at its image token count."""
    from vlmsearch.vlm.embedded import IMAGE_TOKENS
    from vlmsearch.vlm.pricing import image_prompt_tokens, price_for

    price = price_for(model)
    if price is None:
        raise ConfigError(f"no list price for {model!r}")
    prompt = np.asarray(prompt_tokens, dtype=np.float64) + np.asarray(requests) * (
        image_prompt_tokens(model) - IMAGE_TOKENS
    )
    completion = np.asarray(completion_tokens, dtype=np.float64)
    return (prompt * price.input_per_1m + completion * price.output_per_1m) / 1e6


def _mean_ci(v: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    lo, hi = bootstrap_mean_ci(v, rng)
    return (float(np.mean(v)) if len(v) else float("nan")), lo, hi


def _rate(k: int, n: int) -> tuple[float, float, float]:
    lo, hi = wilson_interval(k, n)
    return (k / n if n else float("nan")), lo, hi


def _paired_reduction(
    base: np.ndarray, other: np.ndarray, rng: np.random.Generator, n_boot: int = 2000
) -> tuple[float, float, float]:
    """1 − mean(other)/mean(base) over paired trials, with a paired bootstrap 95 % CI."""
    if len(base) == 0 or base.sum() == 0:
        return float("nan"), float("nan"), float("nan")

    def reduction(x: np.ndarray) -> np.ndarray:  # x: (n_boot, n, 2) resampled pairs
        b = x[..., 0].sum(axis=1)
        return 1.0 - x[..., 1].sum(axis=1) / np.where(b > 0, b, np.nan)

    lo, hi = bootstrap_interval(np.column_stack([base, other]), rng, reduction, n_boot=n_boot)
    return 1.0 - other.sum() / base.sum(), lo, hi


def summarize_query_study(
    trials: pd.DataFrame,
    conditions: Sequence[Condition],
    policies: Sequence[str],
    *,
    model: str = PRICE_MODEL,
    seed: int = 0,
) -> pd.DataFrame:
    """One row per (weighting, policy): queries, tokens, cost, rates and steps with CIs.

    `trials` holds the search study's trial and timing columns plus ``policy`` (the policy
    key). Differences (``*_reduction``, ``d_*_pp``) are against the first policy, paired
    by trial.
    """
    rows = []
    keys = [policy_key(p) for p in policies]
    for c in conditions:
        sub = trials[trials["condition"] == c.key]
        ref = sub[sub["policy"] == keys[0]].set_index("trial").sort_index()
        for spec, key in zip(policies, keys, strict=True):
            rng = np.random.default_rng(seed)
            d = sub[sub["policy"] == key].set_index("trial").sort_index()
            common = d.index.intersection(ref.index)
            d_p, r_p = d.loc[common], ref.loc[common]
            n = len(d)
            q = d["vlm_queries"].to_numpy(dtype=np.float64)
            tokens = (d["prompt_tokens"] + d["completion_tokens"]).to_numpy(dtype=np.float64)
            cost = cost_usd(
                d["prompt_tokens"].to_numpy(),
                d["completion_tokens"].to_numpy(),
                d["vlm_requests"].to_numpy(),
                model,
            )
            conv, corr = int(d["converged"].sum()), int(d["correct"].sum())
            red = _paired_reduction(
                r_p["vlm_queries"].to_numpy(np.float64),
                d_p["vlm_queries"].to_numpy(np.float64),
                rng,
            )
            row = {
                "condition": c.key,
                "label": c.label,
                "policy": key,
                "policy_spec": make_query_policy(spec).spec,  # type: ignore[attr-defined]
                "n": n,
            }
            for name, (m, lo, hi) in (
                ("queries", _mean_ci(q, rng)),
                ("tokens", _mean_ci(tokens, rng)),
                ("cost_usd", _mean_ci(cost, rng)),
                ("steps", _mean_ci(d["steps"].to_numpy(np.float64), rng)),
            ):
                row.update({f"{name}_mean": m, f"{name}_lo": lo, f"{name}_hi": hi})
            for name, k in (("converged", conv), ("correct", corr)):
                r, lo, hi = _rate(k, n)
                row.update({f"{name}_rate": r, f"{name}_lo": lo, f"{name}_hi": hi})
            row["queries_reduction"], row["reduction_lo"], row["reduction_hi"] = red
            for name in ("converged", "correct"):
                diff = d_p[name].astype(float).to_numpy() - r_p[name].astype(float).to_numpy()
                row[f"d_{name}_pp"] = 100.0 * float(diff.mean()) if len(diff) else float("nan")
            rows.append(row)
    return pd.DataFrame(rows)


def target_check(
    summary: pd.DataFrame,
    condition: str = "eig-0.5-0.5",
    *,
    min_reduction: float = 0.30,
    max_drop_pp: float = 5.0,
) -> pd.DataFrame:
    """The selective rows of `condition` that cut queries by >= `min_reduction` against
    `every` while convergence and correct rate stay within `max_drop_pp` points."""
    rows = summary[
        (summary["condition"] == condition) & summary["policy"].str.startswith("selective")
    ]
    ok = (
        (rows["queries_reduction"] >= min_reduction)
        & (rows["d_converged_pp"].abs() <= max_drop_pp)
        & (rows["d_correct_pp"].abs() <= max_drop_pp)
    )
    return rows[ok]


def _pct(r: float, lo: float, hi: float) -> str:
    return f"{100 * r:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def report_markdown(summary: pd.DataFrame, *, trials: int, preset: str, model: str) -> str:
    """The study's table as Markdown (one block per weighting)."""
    lines = [
        f"Query policies on preset `{preset}`, {trials} paired trials per cell; cost at "
        f"{model} list prices (images billed at its image token count). Rates in % "
        "[95 % Wilson]; means [95 % bootstrap]; Δ against `every` on the same trials.",
        "",
        "| weighting | policy | VLM queries | Δ queries | tokens | $ / 1000 episodes "
        "| converged % | Δ conv pp | correct % | Δ correct pp | steps |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in summary.iterrows():
        lines.append(
            f"| {r['label']} | `{r['policy_spec']}` "
            f"| {r['queries_mean']:.1f} [{r['queries_lo']:.1f}, {r['queries_hi']:.1f}] "
            f"| {0.0 - 100 * r['queries_reduction']:+.0f} % "
            f"| {r['tokens_mean']:.0f} | {1000 * r['cost_usd_mean']:.2f} "
            f"| {_pct(r['converged_rate'], r['converged_lo'], r['converged_hi'])} "
            f"| {r['d_converged_pp']:+.1f} "
            f"| {_pct(r['correct_rate'], r['correct_lo'], r['correct_hi'])} "
            f"| {r['d_correct_pp']:+.1f} "
            f"| {r['steps_mean']:.0f} [{r['steps_lo']:.0f}, {r['steps_hi']:.0f}] |"
        )
    return "\n".join(lines) + "\n"


def query_spec(
    preset: Preset,
    policies: Sequence[str],
    conditions: Sequence[Condition],
    *,
    trials: int = 40,
    seed: int = 0,
) -> StudySpec:
    """The query study as data: one cell per policy (``search.query_policy``), paired seeds."""
    backend = BackendSpec().for_preset(preset)
    return StudySpec(
        kind="query",
        preset=preset,
        conditions=tuple(conditions),
        cells=tuple((("search.query_policy", p),) for p in policies),
        names=tuple(policy_key(p) for p in policies),
        trials=trials,
        seed=seed,
        backend=backend,
        record={
            "policies": list(policies),
            "conditions": [dataclasses.asdict(c) for c in conditions],
            "trials": trials,
            "seed": seed,
            "interface": preset.search.interface,
            "backend": backend.to_dict(),
        },
    )


def run_query_study(
    preset: Preset,
    out_dir: Path | str,
    *,
    trials: int = 40,
    seed: int = 0,
    policies: Sequence[str] = QUERY_POLICIES_STUDIED,
    conditions: Sequence[str] | Sequence[Condition] = EIG_WEIGHTINGS,
    executor: str = "local",
    workers: int | None = None,
    progress: bool = True,
    plot: bool = True,
    model: str = PRICE_MODEL,
    concurrency: int = 1,
    save_traces: bool = False,
) -> QueryStudyResult:
    """Run (or resume) every policy's search study and write the comparison.

    One study of the engine (`study.engine.run_study`, resumable from ``OUT/trials.jsonl``):
    a cell per policy (``search.query_policy``) x the weightings. Writes each policy's
    search-study tables in ``OUT/policies/<policy>/``, and ``query_trials.csv`` (every
    trial with its policy), ``query_summary.csv``, ``query_report.md`` and
    ``query_frontier.png`` (queries against correct rate).
    Policy specs are checked before anything runs (a bad one raises `ConfigError`).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    specs = [make_query_policy(p).spec for p in policies]  # type: ignore[attr-defined]
    if not specs:
        raise ConfigError("the query study needs at least one policy")
    if len(set(specs)) != len(specs):
        raise ConfigError(f"repeated query policy in {list(policies)!r}")
    conds = (
        list(conditions)
        if all(isinstance(c, Condition) for c in conditions)
        else parse_conditions(",".join(str(c) for c in conditions))
    )
    cost_usd(np.zeros(1), np.zeros(1), np.zeros(1), model)  # an unpriced model fails now
    spec = query_spec(preset, specs, conds, trials=trials, seed=seed)  # type: ignore[arg-type]
    keys, t_max = spec.keys, preset.search.t_max  # a query policy changes no horizon

    def tables(out: Path, records: list[dict[str, Any]]) -> pd.DataFrame:
        """Each policy's search-study tables in ``policies/<policy>/``; every trial."""
        frames = []
        for key in keys:
            mine = [r for r in records if r["cell"] == key]
            full, _ = write_tables(out / "policies" / key, mine, conds, t_max)  # type: ignore[arg-type]
            frames.append(full.assign(policy=key))
        df = pd.concat(frames, ignore_index=True)
        atomic_write(out / "query_trials.csv", lambda f: df.to_csv(f, index=False))
        return df

    run = run_study(spec, out, tables, executor=executor, workers=workers, progress=progress,
                    concurrency=concurrency, save_traces=save_traces,
                    desc="query study")  # fmt: skip
    df = run.tables
    summary = summarize_query_study(df, conds, specs, model=model, seed=seed)  # type: ignore[arg-type]
    atomic_write(out / "query_summary.csv", lambda f: summary.to_csv(f, index=False))
    text = report_markdown(summary, trials=trials, preset=preset.name, model=model)
    atomic_write_text(out / "query_report.md", text)
    figure = None
    if plot:
        from vlmsearch.study.query_plots import plot_query_frontier

        figure = out / "query_frontier.png"
        plot_query_frontier(summary, figure)
    return QueryStudyResult(out, df, summary, figure, time.perf_counter() - t0)
