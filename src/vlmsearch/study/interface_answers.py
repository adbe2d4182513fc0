"""Collecting the interface study's answer table: targets, seeded queries, one row per answer.

`collect_answers` asks a backend every vocabulary attribute of every target through each
interface and returns the table (`ANSWER_COLUMNS`, failed answers included);
`write_answers`/`load_answers` store it (parquet, or CSV when pyarrow is missing).
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlmsearch.config import BlurConfig
from vlmsearch.errors import ConfigError
from vlmsearch.study.store import have_pyarrow
from vlmsearch.study.targets import BlurSpec, TargetRecord, TargetSet, make_target_set
from vlmsearch.util import atomic_write
from vlmsearch.vlm.base import Backend, Usage, attribute_queries
from vlmsearch.vlm.interfaces import get_interface, interface_names
from vlmsearch.vlm.interfaces.base import ElicitationInterface
from vlmsearch.vlm.quality import image_quality
from vlmsearch.vlm.query import query_vlm
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "ANSWER_COLUMNS",
    "collect_answers",
    "condition_name",
    "load_answers",
    "make_study_targets",
    "parse_interfaces",
    "preset_blur",
    "stable_hash",
    "target_rows",
    "wrap_cache",
    "write_answers",
]

#: One row per (condition, target, interface, attribute) answer.
ANSWER_COLUMNS: tuple[str, ...] = (
    "condition",
    "target_id",
    "interface",
    "attribute",
    "true_value",
    "true_index",
    "blur",  # the simulator's level: for analysis only, never seen by the VLM or calibration
    "quality",  # image_quality of the view: what the robot can know
    "distribution",  # q over the attribute's values (vocabulary order); None if failed
    "predicted",  # argmax value; None if failed
    "confidence",  # max q; NaN if failed
    "correct",  # predicted == true_value; None if failed
    "raw",  # JSON list of the answer texts of the query (shared by its attributes)
    "error",  # "" or the MalformedAnswerError subclass name
    "error_message",
    "n_requests",
    "cached",
    "latency_s",
)


def condition_name(blur: str) -> str:
    """Condition label of a target set's blur label: "sharp", "blur-uniform", "blur-0.5"."""
    return "sharp" if blur == "sharp" else f"blur-{blur}"


def parse_interfaces(spec: str | Sequence[str]) -> tuple[str, ...]:
    """Interface names from "all" or a comma list (or a sequence); unknown names raise."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [n for n in names if n]
    if names == ["all"]:
        return interface_names()
    if not names:
        raise ConfigError("no interface given; use 'all' or a comma list")
    known = interface_names()
    bad = [n for n in names if n not in known]
    if bad:
        raise ConfigError(
            f"unknown interface(s) {', '.join(map(repr, bad))}; known: {', '.join(known)}"
        )
    return tuple(dict.fromkeys(names))


def preset_blur(blur: BlurConfig) -> BlurSpec:
    """The target-set blur spec of a preset's blur range: U[0, 1] is "uniform", a point its level.

    Target sets draw blur from U[0, 1] or use one level (`make_target_set`); any other range
    raises `ConfigError` rather than silently studying a different blur.
    """
    if (blur.low, blur.high) == (0.0, 1.0):
        return "uniform"
    if blur.low == blur.high:
        return "sharp" if blur.low == 0.0 else float(blur.low)
    raise ConfigError(
        f"blur range [{blur.low:g}, {blur.high:g}]: the interface-study and calibration targets "
        "draw blur from U[0, 1] or use one level; keep blur at [0, 1] or set blur.low = "
        "blur.high (`study interface` and `study calibrate` also take --blur LEVEL)"
    )


def make_study_targets(
    n: int,
    vocabulary: Vocabulary | str = "paper",
    *,
    seed: int = 0,
    blur: BlurSpec = "uniform",
    image_size: int = 64,
    appearance_jitter: float = 0.0,
    sharp_twin: bool = True,
    world_engine: str = "grid",
) -> dict[str, TargetSet]:
    """The evaluation target sets of a study, by condition (see module docstring).

    `world_engine` "miniworld" (a preset's ``world.engine``) gives first-person crops of the
    3D world (`targets.make_target_set_3d`): one condition, "sharp" (3D crops are not
    blurred, so there is no sharp twin).
    """
    kw: dict[str, Any] = {
        "split": "eval",
        "seed": seed,
        "image_size": image_size,
        "appearance_jitter": appearance_jitter,
        "world_engine": world_engine,
    }
    main = make_target_set(n, vocabulary, blur=blur, **kw)
    sets = {condition_name(main.blur): main}
    if sharp_twin and main.blur != "sharp":
        sets["sharp"] = make_target_set(n, main.vocabulary, blur="sharp", **kw)
    return sets


def stable_hash(name: str) -> int:
    """CRC-32 of a name: a seed component that does not depend on order or process."""
    return zlib.crc32(name.encode("utf-8"))


def _query_seed(seed: int, condition: str, index: int, interface: str) -> int:
    ss = np.random.SeedSequence(
        [int(seed), stable_hash(condition), int(index), stable_hash(interface)]
    )
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def target_rows(
    backend: Backend,
    interfaces: Sequence[ElicitationInterface],
    record: TargetRecord,
    index: int,
    vocabulary: Vocabulary,
    condition: str,
    seed: int,
) -> tuple[list[dict[str, Any]], Usage]:
    """The answer rows (one per attribute) of each interface asked about `record`."""
    attrs = attribute_queries(vocabulary)
    quality = image_quality(record.image) if record.quality is None else record.quality
    truth = record.attribute_dict()
    rows: list[dict[str, Any]] = []
    usage = Usage()
    for itf in interfaces:
        res = query_vlm(
            backend, itf, record.image, attrs, seed=_query_seed(seed, condition, index, itf.name)
        )
        usage = usage + res.usage
        raw = json.dumps(list(res.raw))
        for fam in vocabulary:
            true_value = truth[fam.name]
            row: dict[str, Any] = {
                "condition": condition,
                "target_id": record.target_id,
                "interface": itf.name,
                "attribute": fam.name,
                "true_value": true_value,
                "true_index": fam.index(true_value),
                "blur": record.blur,
                "quality": quality,
                "distribution": None,
                "predicted": None,
                "confidence": float("nan"),
                "correct": None,
                "raw": raw,
                "error": "",
                "error_message": "",
                "n_requests": res.n_requests,
                "cached": res.cached,
                "latency_s": res.latency_s,
            }
            q = None if res.distributions is None else res.distributions.get(fam.name)
            if res.error is not None:
                row["error"] = type(res.error).__name__
                row["error_message"] = str(res.error)
            elif q is None:
                row["error"] = "MissingAttribute"
                row["error_message"] = f"the parsed answer has no distribution for {fam.name!r}"
            else:
                qa = np.asarray(q, dtype=np.float64)
                k = int(np.argmax(qa))
                row.update(
                    distribution=[float(x) for x in qa],
                    predicted=fam.values[k],
                    confidence=float(qa[k]),
                    correct=bool(fam.values[k] == true_value),
                )
            rows.append(row)
    return rows, usage


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="query", leave=False, dynamic_ncols=True)


def wrap_cache(backend: Backend, cache: Any) -> Backend:
    """`backend` behind a `CachedBackend` on `cache` (a `ResponseCache` or a path), if given."""
    if cache is None:
        return backend
    from vlmsearch.vlm.cache import CachedBackend

    if isinstance(backend, CachedBackend):
        return backend
    return CachedBackend(backend, cache)


def collect_answers(
    backend: Backend,
    interfaces: Sequence[str | ElicitationInterface],
    targets: TargetSet,
    *,
    seed: int = 0,
    condition: str | None = None,
    cache: Any = None,
    workers: int = 1,
    progress: bool = False,
    usage_sink: list[Usage] | None = None,
) -> pd.DataFrame:
    """The answer table (`ANSWER_COLUMNS`) of `interfaces` on one target set.

    `cache` (a `ResponseCache` or a path) wraps the backend in a `CachedBackend`. `workers`
    > 1 queries targets from that many threads (for network backends; rows stay in target
    order and the answers do not change). Interfaces that need a capability the backend lacks
    raise `CapabilityError` before any query.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    itfs = [get_interface(i) for i in interfaces]
    be = wrap_cache(backend, cache)
    for itf in itfs:
        itf.check(be.capabilities)
    cond = condition if condition is not None else condition_name(targets.blur)
    from vlmsearch.study.elicitation import ElicitTask, InterfaceArm, collect_items

    template = ElicitTask(targets=targets, label=cond, study_seed=seed, backend=be)
    tasks = [
        dataclasses.replace(template, condition=InterfaceArm(itf.name, itf), trial=i)
        for i in range(len(targets))
        for itf in itfs
    ]
    bar = _progress_bar(len(tasks), progress, f"{cond}: {len(itfs)} interface(s)")
    try:
        items = collect_items(tasks, workers, on_done=None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    if usage_sink is not None:
        usage_sink.append(
            Usage(
                prompt_tokens=sum(r["prompt_tokens"] for r in items),
                completion_tokens=sum(r["completion_tokens"] for r in items),
            )
        )
    flat = [row for r in items for row in r["rows"]]
    return pd.DataFrame(flat, columns=list(ANSWER_COLUMNS))


def write_answers(answers: pd.DataFrame, out: Path) -> Path:
    """Write the answer table to `out`/answers.parquet (answers.csv without pyarrow)."""
    if not have_pyarrow("the answers go to answers.csv instead of answers.parquet"):
        path = out / "answers.csv"
        csv = answers.copy()
        csv["distribution"] = [None if d is None else json.dumps(d) for d in csv["distribution"]]
        atomic_write(path, lambda p: csv.to_csv(p, index=False))
        return path
    path = out / "answers.parquet"
    atomic_write(path, lambda p: answers.to_parquet(p, index=False))
    return path


def load_answers(out_dir: Path | str) -> pd.DataFrame:
    """Read a study's answer table back (parquet, or the CSV fallback)."""
    out = Path(out_dir)
    if (out / "answers.parquet").exists():
        df = pd.read_parquet(out / "answers.parquet")
        df["distribution"] = pd.Series(
            [None if d is None else [float(x) for x in d] for d in df["distribution"]],
            index=df.index,
            dtype=object,
        )
        return df
    df = pd.read_csv(out / "answers.csv", keep_default_na=False, na_values={"confidence": [""]})
    df["distribution"] = [json.loads(d) if d else None for d in df["distribution"]]
    return df
