"""Calibration of the VLM evidence: reliability weights w_t^a and the semantic observation model.

Fitted on the *calibration split* (never the evaluation images), per attribute, as a function
of the observation quality the robot can compute itself (`vlmsearch.vlm.quality.image_quality`,
never the simulator's blur level; DESIGN §3, paper §III-C):

1. Quality bins: interior edges at the 1/B, …, (B−1)/B quantiles of the calibration images'
   quality (one set of edges shared by all attributes: one image has one sharpness).
2. Weights: for each attribute a and bin b, the w ∈ [0, 1] minimizing the mean NLL of the
   tempered answer q^w / Σ q^w (q floored at `EPS_Q` first, as eq. 7 does) — temperature
   scaling clipped to [0, 1]; w = 1 trusts the answer as is, w = 0 ignores it. A share
   `holdout` of the calibration *targets* is kept out of this fit and reports the held-out
   NLL before (w = 1) and after tempering.
3. Observation model (what the planner marginalizes): per attribute and bin, the share of
   calibration views in the bin and S representative answers for each true value — the
   answers actually observed for that (bin, true value), drawn (seeded) to exactly S.

A fit is saved as versioned JSON (`Calibration.save`, `load_calibration`; the format is in
`vlmsearch.belief.calibration_format`). Querying a VLM on the calibration split and fitting
its answers is `vlmsearch.study.calibration_study.run_calibration`.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar
from scipy.special import logsumexp

# The file format and its loaders, re-exported: `vlmsearch.belief.calibration` stays the one
# import path for everything calibration.
from vlmsearch.belief.calibration_format import (
    BinReport,
    Calibration,
)
from vlmsearch.belief.observation_model import (
    AttributeObservationModel,
    SemanticObservationModel,
)
from vlmsearch.belief.semantic import EPS_Q
from vlmsearch.errors import CalibrationError, ConfigError
from vlmsearch.util import package_version
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "DEFAULT_HOLDOUT",
    "DEFAULT_N_BINS",
    "DEFAULT_N_SAMPLES",
    "AttributeAnswers",
    "answers_from_table",
    "fit_calibration",
    "fit_weight",
    "quality_edges",
    "temper",
    "tempered_nll",
]

#: Quality bins per attribute. Four quantile bins leave ~90 fitting answers per (attribute,
#: bin) with the paper's 500 targets and a 25 % hold-out: enough for a one-parameter fit.
DEFAULT_N_BINS = 4
#: Representative answers per (bin, true value) kept for the planner (the model's S).
DEFAULT_N_SAMPLES = 32
#: Share of calibration targets held out to report NLL before/after tempering.
DEFAULT_HOLDOUT = 0.25

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# the maths


def temper(q: ArrayLike, w: float) -> FloatArray:
    """q^w / Σ q^w along the last axis, q floored at `EPS_Q` first.

    This is eq. 7–8 applied to one answer from a uniform prior (Λ = 0): the fused belief a
    single answer of weight w produces.
    """
    logq = w * np.log(np.maximum(np.asarray(q, dtype=np.float64), EPS_Q))
    return np.exp(logq - logsumexp(logq, axis=-1, keepdims=True))


def tempered_nll(q: ArrayLike, labels: ArrayLike, w: float) -> float:
    """Mean −ln of the tempered probability of the true value (nats); NaN for no answers."""
    qa = np.asarray(q, dtype=np.float64)
    y = np.asarray(labels, dtype=np.int64)
    if qa.shape[0] == 0:
        return float("nan")
    logq = w * np.log(np.maximum(qa, EPS_Q))
    ll = logq[np.arange(y.size), y] - logsumexp(logq, axis=-1)
    return float(-ll.mean())


def fit_weight(q: ArrayLike, labels: ArrayLike) -> float:
    """argmin over w ∈ [0, 1] of `tempered_nll` (bounded Brent, endpoints checked).

    No answers give w = 1 (nothing says the answers are worse than they claim).
    """
    qa = np.asarray(q, dtype=np.float64)
    y = np.asarray(labels, dtype=np.int64)
    if y.size == 0:
        return 1.0
    res = minimize_scalar(
        lambda w: tempered_nll(qa, y, float(w)),
        bounds=(0.0, 1.0),
        method="bounded",
        options={"xatol": 1e-4},
    )
    best = [(tempered_nll(qa, y, 1.0), 1.0), (tempered_nll(qa, y, 0.0), 0.0)]
    if res.success:
        best.append((float(res.fun), float(res.x)))
    # min over (nll, w); ties prefer the larger weight (less information thrown away)
    return float(min(best, key=lambda t: (t[0], -t[1]))[1])


def quality_edges(quality: ArrayLike, n_bins: int) -> FloatArray:
    """Interior bin edges at the quantiles of `quality` (duplicates dropped; may be empty).

    Bin b holds e_b <= quality < e_{b+1} (`np.searchsorted(edges, q, side="right")`), the
    convention of `AttributeObservationModel`. Ties can merge bins, so there may be fewer
    than `n_bins`.
    """
    qa = np.asarray(quality, dtype=np.float64)
    qa = qa[np.isfinite(qa)]
    if n_bins < 1:
        raise ConfigError(f"number of quality bins must be >= 1, got {n_bins}")
    if n_bins == 1 or qa.size == 0:
        return np.zeros(0)
    edges = np.unique(np.quantile(qa, np.arange(1, n_bins) / n_bins))
    # An edge at the minimum would leave bin 0 empty: a mass of tied lowest qualities (e.g.
    # views with no visible object score exactly 0) gets a bin of its own instead.
    lo = qa.min()
    above = qa[qa > lo]
    if np.any(edges <= lo) and above.size:
        edges = np.unique(np.where(edges <= lo, above.min(), edges))
    return edges[edges > lo]


# ---------------------------------------------------------------------------------------------
# inputs and results


@dataclass(frozen=True)
class AttributeAnswers:
    """Successful answers about one attribute: q (n, K), true index (n,), quality (n,), target."""

    name: str
    values: tuple[str, ...]
    q: FloatArray
    labels: NDArray[np.int64]
    quality: FloatArray
    target_ids: tuple[str, ...]

    def __post_init__(self) -> None:
        n, k = len(self.labels), len(self.values)
        if np.shape(self.q) != (n, k) or np.shape(self.quality) != (n,):
            raise CalibrationError(
                f"answers for {self.name!r}: need q ({n}, {k}) and quality ({n},), got "
                f"{np.shape(self.q)} and {np.shape(self.quality)}"
            )
        if len(self.target_ids) != n:
            raise CalibrationError(f"answers for {self.name!r}: need one target id per answer")


def answers_from_table(table: Any, vocabulary: Vocabulary) -> dict[str, AttributeAnswers]:
    """`AttributeAnswers` per vocabulary attribute from an interface-study answer table.

    `table` is a pandas DataFrame (or anything `pandas.DataFrame` accepts) with the columns of
    `vlmsearch.study.interface_study.ANSWER_COLUMNS`; failed answers (non-empty ``error``)
    are left out here — the caller reports how many there were.
    """
    import pandas as pd

    df = table if isinstance(table, pd.DataFrame) else pd.DataFrame(table)
    ok = df[df["error"].fillna("") == ""]
    out: dict[str, AttributeAnswers] = {}
    for fam in vocabulary:
        sub = ok[ok["attribute"] == fam.name]
        q = np.array([list(d) for d in sub["distribution"]], dtype=np.float64).reshape(-1, fam.k)
        out[fam.name] = AttributeAnswers(
            name=fam.name,
            values=fam.values,
            q=q,
            labels=np.array([fam.index(v) for v in sub["true_value"]], dtype=np.int64),
            quality=sub["quality"].to_numpy(dtype=np.float64),
            target_ids=tuple(str(t) for t in sub["target_id"]),
        )
    return out


# ---------------------------------------------------------------------------------------------
# fitting


def _holdout_mask(target_ids: Sequence[str], holdout_targets: frozenset[str]) -> NDArray[np.bool_]:
    return np.fromiter(
        (t in holdout_targets for t in target_ids), dtype=bool, count=len(target_ids)
    )


def _representatives(
    q: FloatArray, labels: NDArray[np.int64], k: int, s: int, rng: np.random.Generator
) -> FloatArray:
    """(K, S, K) representative answers per true value from one bin's answers.

    Observed answers for that true value, drawn to exactly S (without replacement when
    there are enough). A true value with no answer in the bin borrows the bin's answers for
    other true values with the two values' entries swapped (the interface's confusion
    pattern, relabelled); a bin with no answers at all gets the uniform distribution.
    """
    out = np.empty((k, s, k))
    for v in range(k):
        pool = q[labels == v]
        if len(pool) == 0 and len(q):
            pool = q.copy()
            for i, lab in enumerate(labels):
                pool[i, [v, lab]] = pool[i, [lab, v]]
        if len(pool) == 0:
            out[v] = 1.0 / k
            continue
        pick = rng.choice(len(pool), size=s, replace=len(pool) < s)
        out[v] = pool[pick]
    out = np.maximum(out, 0.0)
    out /= out.sum(axis=-1, keepdims=True)
    return out


def fit_calibration(
    answers: Mapping[str, AttributeAnswers],
    vocabulary: Vocabulary,
    *,
    interface: str,
    n_bins: int = DEFAULT_N_BINS,
    n_samples: int = DEFAULT_N_SAMPLES,
    holdout: float = DEFAULT_HOLDOUT,
    seed: int = 0,
    image_quality: ArrayLike | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> Calibration:
    """Fit weights and the observation model from calibration answers (module docstring).

    `image_quality` is the quality of every calibration *image* (one per target view; it
    sets the bin edges and bin probabilities); default: the qualities of the answers of the
    first attribute. `seed` splits the targets into fit/hold-out and draws the
    representative answers. Every vocabulary attribute needs answers.
    """
    if not 0.0 <= holdout < 1.0:
        raise ConfigError(f"holdout must be in [0, 1), got {holdout}")
    if n_samples < 1:
        raise ConfigError(f"n_samples must be >= 1, got {n_samples}")
    missing = [
        f.name for f in vocabulary if f.name not in answers or not len(answers[f.name].labels)
    ]
    if missing:
        raise CalibrationError(f"no calibration answers for: {', '.join(missing)}")
    ss = np.random.SeedSequence(int(seed))
    split_rng, sample_rng = (np.random.default_rng(c) for c in ss.spawn(2))

    all_targets = sorted({t for a in answers.values() for t in a.target_ids})
    n_hold = round(holdout * len(all_targets))
    if holdout > 0 and len(all_targets) - n_hold < 1:
        raise CalibrationError("too few calibration targets to hold any out")
    held = frozenset(all_targets[i] for i in split_rng.permutation(len(all_targets))[:n_hold])

    if image_quality is None:
        image_quality = answers[vocabulary.families[0].name].quality
    iq = np.asarray(image_quality, dtype=np.float64)
    edges = quality_edges(iq, n_bins)
    n_b = edges.size + 1
    img_bins = np.searchsorted(edges, iq, side="right")
    bin_probs = np.bincount(img_bins, minlength=n_b).astype(np.float64)
    bin_probs = bin_probs / bin_probs.sum() if bin_probs.sum() else np.full(n_b, 1.0 / n_b)
    bounds = np.concatenate([[-np.inf], edges, [np.inf]])

    models = []
    reports: dict[str, tuple[BinReport, ...]] = {}
    holdout_nll: dict[str, dict[str, float]] = {}
    pooled_before: list[float] = []
    pooled_after: list[float] = []
    for fam in vocabulary:
        a = answers[fam.name]
        if a.values != fam.values:
            raise CalibrationError(
                f"answers for {fam.name!r} use values {list(a.values)}, vocabulary has "
                f"{list(fam.values)}"
            )
        hold = _holdout_mask(a.target_ids, held)
        bins = np.searchsorted(edges, a.quality, side="right")
        weights = np.ones(n_b)
        answer_samples = np.empty((n_b, fam.k, n_samples, fam.k))
        reps = []
        before_terms = np.full(a.labels.size, np.nan)
        after_terms = np.full(a.labels.size, np.nan)
        for b in range(n_b):
            in_b = bins == b
            fit = in_b & ~hold
            if not fit.any():  # nothing to fit in this bin: use the attribute's other bins
                fit = ~hold
            w = fit_weight(a.q[fit], a.labels[fit])
            weights[b] = w
            ho = in_b & hold
            for mask_terms, ww in ((before_terms, 1.0), (after_terms, w)):
                if ho.any():
                    logq = ww * np.log(np.maximum(a.q[ho], EPS_Q))
                    mask_terms[ho] = -(
                        logq[np.arange(ho.sum()), a.labels[ho]] - logsumexp(logq, axis=-1)
                    )
            answer_samples[b] = _representatives(
                a.q[in_b], a.labels[in_b], fam.k, n_samples, sample_rng
            )
            pred = a.q[in_b].argmax(axis=1) if in_b.any() else np.zeros(0, dtype=np.int64)
            reps.append(
                BinReport(
                    bin=b,
                    lo=float(bounds[b]),
                    hi=float(bounds[b + 1]),
                    weight=w,
                    n_fit=int((in_b & ~hold).sum()),
                    n_holdout=int(ho.sum()),
                    accuracy=float(np.mean(pred == a.labels[in_b])) if in_b.any() else float("nan"),
                    nll_fit_before=tempered_nll(a.q[in_b & ~hold], a.labels[in_b & ~hold], 1.0),
                    nll_fit_after=tempered_nll(a.q[in_b & ~hold], a.labels[in_b & ~hold], w),
                    nll_holdout_before=tempered_nll(a.q[ho], a.labels[ho], 1.0),
                    nll_holdout_after=tempered_nll(a.q[ho], a.labels[ho], w),
                )
            )
        reports[fam.name] = tuple(reps)
        hb, ha = before_terms[hold], after_terms[hold]
        holdout_nll[fam.name] = {
            "before": float(hb.mean()) if hb.size else float("nan"),
            "after": float(ha.mean()) if ha.size else float("nan"),
            "n": int(hb.size),
        }
        pooled_before.extend(hb.tolist())
        pooled_after.extend(ha.tolist())
        models.append(
            AttributeObservationModel(
                name=fam.name,
                values=fam.values,
                edges=edges,
                bin_probs=bin_probs,
                weights=weights,
                answers=answer_samples,
            )
        )
    holdout_nll["all"] = {
        "before": float(np.mean(pooled_before)) if pooled_before else float("nan"),
        "after": float(np.mean(pooled_after)) if pooled_after else float("nan"),
        "n": len(pooled_before),
    }
    model = SemanticObservationModel(
        attributes=tuple(models),
        source="calibration",
        interface=interface,
        vocabulary=vocabulary.name,
    )
    meta = dict(metadata or {})
    meta.setdefault("created", _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    meta.setdefault("package_version", package_version())
    meta.update(
        n_bins=int(n_bins),
        n_samples=int(n_samples),
        holdout=float(holdout),
        fit_seed=int(seed),
        n_targets_total=len(all_targets),
        n_targets_holdout=n_hold,
        quality_measure="vlmsearch.vlm.quality.image_quality",
        quality_edges=edges.tolist(),
    )
    return Calibration(model, vocabulary, interface, reports, holdout_nll, meta)
