"""The calibration study: query a VLM on the calibration split and fit its reliability weights.

`run_calibration` renders the calibration targets (`make_target_set(split="calibration")`,
never an evaluation image), collects one interface's answers and hands them to
`vlmsearch.belief.calibration.fit_calibration`, which owns the maths and the file format.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.belief.calibration import (
    DEFAULT_HOLDOUT,
    DEFAULT_N_BINS,
    DEFAULT_N_SAMPLES,
    answers_from_table,
    fit_calibration,
)
from vlmsearch.belief.calibration_format import Calibration
from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.study.elicitation import answer_rows, elicit_on_engine, live_backend
from vlmsearch.study.interface_answers import ANSWER_COLUMNS, collect_answers
from vlmsearch.study.targets import BlurSpec, TargetSet, make_target_set
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "MIN_CALIBRATION_TARGETS",
    "MIN_TARGETS_PER_BIN",
    "min_calibration_targets",
    "run_calibration",
]

#: Fewest calibration targets, and fewest per quality bin: below that some bins have no
#: answers to fit or hold out, and the fit degenerates (every w = 1, nothing held out).
MIN_CALIBRATION_TARGETS = 20
MIN_TARGETS_PER_BIN = 5


def min_calibration_targets(n_bins: int) -> int:
    """The fewest targets a calibration with `n_bins` quality bins takes."""
    return max(MIN_CALIBRATION_TARGETS, MIN_TARGETS_PER_BIN * int(n_bins))


def run_calibration(
    backend: Any,
    interface: str = "direct-score",
    *,
    n_targets: int = 500,
    vocabulary: Vocabulary | str = "paper",
    seed: int = 0,
    blur: BlurSpec = "uniform",
    image_size: int = 64,
    appearance_jitter: float = 0.0,
    world_engine: str = "grid",
    n_bins: int = DEFAULT_N_BINS,
    n_samples: int = DEFAULT_N_SAMPLES,
    holdout: float = DEFAULT_HOLDOUT,
    cache: Any = None,
    workers: int = 1,
    progress: bool = False,
    preset: Preset | None = None,
    out: Path | str | None = None,
    engine: Mapping[str, Any] | None = None,
) -> Calibration:
    """Query `backend` with `interface` on the calibration split and fit (`fit_calibration`).

    The calibration split (`make_target_set(split="calibration")`) shares no image with the
    evaluation split of any study. Failed answers are left out of the fit and counted in
    ``metadata["failures"]``. `preset` (the effective preset the targets and the backend
    were built from) is recorded in the metadata. `backend`: a backend object or a
    `BackendSpec` (built in each worker). With `out` (a folder) the answers are collected
    on the study engine (`elicitation.elicit_on_engine`: one trial is one target; lock,
    kind check, a trial log a killed run resumes from, `engine`'s executor, workers,
    concurrency and traces); the fit's own settings (bins, samples, holdout) are not part
    of that folder's identity, so a refit reuses its answers.
    """
    if n_targets < min_calibration_targets(n_bins):
        raise ConfigError(
            f"{n_targets} calibration targets are too few for {n_bins} quality bins: give at "
            f"least {min_calibration_targets(n_bins)}"
        )
    vocab = get_vocabulary(vocabulary) if isinstance(vocabulary, str) else vocabulary
    targets = make_target_set(
        n_targets,
        vocab,
        split="calibration",
        seed=seed,
        blur=blur,
        image_size=image_size,
        appearance_jitter=appearance_jitter,
        world_engine=world_engine,
    )
    if out is None:
        table = collect_answers(
            live_backend(backend),
            [interface],
            targets,
            seed=seed,
            cache=cache,
            workers=workers,
            progress=progress,
            condition=targets.blur,
        )
    else:
        table = _on_engine(
            backend, interface, targets, Path(out), seed=seed, preset=preset, cache=cache,
            workers=workers, progress=progress, engine=engine,
        )  # fmt: skip
    backend = live_backend(backend)
    per_image = table.drop_duplicates("target_id")["quality"].to_numpy(dtype=np.float64)
    failures = {
        fam.name: int(((table["attribute"] == fam.name) & (table["error"].fillna("") != "")).sum())
        for fam in vocab
    }
    meta = {
        "backend": getattr(backend, "name", type(backend).__name__),
        "model": getattr(backend, "model", None),
        "seeds": {"targets": int(seed), "fit": int(seed)},
        "n": int(n_targets),
        "split": "calibration",
        "blur": targets.blur,
        "image_size": int(image_size),
        "appearance_jitter": float(appearance_jitter),
        "failures": failures,
    }
    if preset is not None:
        meta["preset"] = preset.to_dict()
    return fit_calibration(
        answers_from_table(table, vocab),
        vocab,
        interface=interface,
        n_bins=n_bins,
        n_samples=n_samples,
        holdout=holdout,
        seed=seed,
        image_quality=per_image,
        metadata=meta,
    )


def _on_engine(
    backend: Any,
    interface: str,
    targets: TargetSet,
    out: Path,
    *,
    seed: int,
    preset: Preset | None,
    cache: Any,
    workers: int,
    progress: bool,
    engine: Mapping[str, Any] | None,
) -> pd.DataFrame:
    """The calibration answers collected on the study engine in `out` (see `run_calibration`)."""
    from vlmsearch.vlm.interfaces import get_interface

    itf = get_interface(interface)
    be = live_backend(backend)

    def table(_out: Path, records: list[dict[str, Any]]) -> pd.DataFrame:
        rows = answer_rows(records, [targets.blur], [itf.name])
        return pd.DataFrame(rows, columns=list(ANSWER_COLUMNS))

    record = {
        "backend": getattr(be, "name", type(be).__name__),
        "model": getattr(be, "model", None),
        "interface": itf.name,
        "targets": targets.describe(),
        "n_targets": len(targets),
        "vocabulary": targets.vocabulary.to_dict(),
        "seed": int(seed),
    }
    answers: pd.DataFrame = elicit_on_engine(
        "calibrate", backend, [itf], {targets.blur: targets}, out, table, seed=seed,
        preset=preset, record=record, cache=cache, workers=workers, progress=progress,
        engine=engine,
    )  # fmt: skip
    return answers
