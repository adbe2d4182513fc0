"""Trace loading and validation: round trips, version-1 traces, one-line errors."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlmsearch.belief.spatial import binary_entropy
from vlmsearch.episode import EpisodeResult
from vlmsearch.records._fields import TraceError
from vlmsearch.replay import (
    Replay,
    load_trace,
    query_images,
    replay_from_records,
    replay_from_result,
)


def _records(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _write(path: Path, records: list[Any]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


def test_load_round_trip(episode: EpisodeResult, trace_file: Path) -> None:
    rep = load_trace(trace_file)
    assert isinstance(rep, Replay) and rep.version == 2
    assert len(rep.steps) == episode.steps + 1
    assert rep.shape == (12, 12) and rep.n_total == 6 and rep.eta == 0.95
    assert rep.result["steps"] == episode.steps
    assert rep.ground_truth is not None and rep.ground_truth["target_id"] == episode.target_id
    assert set(rep.vocabulary) == {"color", "shape", "pattern"}
    assert rep.description and all(v in rep.vocabulary[a] for a, v in rep.description.items())
    same = replay_from_result(episode)
    assert same.steps == rep.steps and same.header == rep.header


def test_occupancy_map_matches_recorded_entropy(trace_file: Path) -> None:
    rep = load_trace(trace_file)
    w, h = rep.shape
    p0 = rep.occupancy(0)
    assert p0 is not None and p0.shape == (h, w)
    prior = rep.n_total / (w * h)
    x, y = rep.steps[0].position
    far = np.ones((h, w), bool)
    far[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2] = False  # the first footprint
    assert np.allclose(p0[far], prior, atol=2e-5)
    for t in range(len(rep.steps)):
        occ = rep.occupancy(t)
        assert occ is not None
        # uint16 quantization: entropy recomputed from the map is within a few millibits
        assert float(binary_entropy(occ).sum()) == pytest.approx(rep.steps[t].H_sp, abs=0.01)


def test_confident_step_is_the_last_step_of_a_converged_episode(episode: EpisodeResult) -> None:
    rep = replay_from_result(episode)
    assert episode.converged
    assert rep.confident_step() == episode.steps
    assert rep.max_pi(episode.steps) == pytest.approx(episode.declared_probability)


def test_version_1_traces_still_load(trace_file: Path, tmp_path: Path) -> None:
    recs = _records(trace_file)
    for k in ("format", "version", "task", "occupancy_encoding"):
        recs[0].pop(k)
    for step in recs[1:]:
        step.pop("occupancy")
        for q in step["queries"]:
            for k in ("image_sha256", "weights", "fused", "vlm_seed"):
                q.pop(k)
    rep = load_trace(_write(tmp_path / "v1.jsonl", recs))
    assert rep.version == 1 and rep.occupancy(0) is None
    assert rep.description == load_trace(trace_file).description
    imgs = query_images(rep)  # checked against the recorded blur draws instead of digests
    assert imgs.note is None and len(imgs.images) == imgs.n_queries


def test_query_images_are_re_rendered_and_checked(trace_file: Path, tmp_path: Path) -> None:
    rep = load_trace(trace_file)
    imgs = query_images(rep)
    n = sum(len(s.queries) for s in rep.steps)
    assert imgs.n_queries == n and len(imgs.images) == n and imgs.note is None
    side = rep.preset["world"]["image_size"]
    assert all(im.shape == (side, side, 3) and im.dtype == np.uint8 for im in imgs.images.values())
    recs = _records(trace_file)
    step = next(s for s in recs[1:] if s["queries"])
    step["queries"][0]["image_sha256"] = "0" * 16
    bad = query_images(load_trace(_write(tmp_path / "tampered.jsonl", recs)))
    assert len(bad.images) == n - 1 and bad.note and "1 of" in bad.note


Mutation = Callable[[list[dict[str, Any]]], None]


def _set(index: int, key: str, value: Any) -> Mutation:
    def f(recs: list[dict[str, Any]]) -> None:
        recs[index][key] = value

    return f


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r.pop(0), "first line is not a trace header"),
        (lambda r: r[0].pop("preset"), "grid size"),
        (_set(0, "format", "something.else"), "not a vlmsearch episode trace"),
        (_set(0, "version", 99), "newer"),
        (lambda r: r.__delitem__(slice(1, None)), "no steps"),
        (_set(2, "step", 7), "expected step 1"),
        (_set(1, "position", [99, 0]), "position"),
        (_set(1, "H_sem", "high"), "H_sem"),
        (_set(1, "posterior", {"candidates": [{"cell": [0, 0]}]}), "posterior"),
        (_set(1, "occupancy", "AAAA"), "occupancy"),
        (_set(1, "path", [[1, 2, 3]]), "path"),
        (_set(1, "queries", [{"cell": "here"}]), "queries"),
    ],
)
def test_malformed_traces_raise_one_line_errors(
    trace_file: Path, tmp_path: Path, mutate: Mutation, message: str
) -> None:
    recs = _records(trace_file)
    mutate(recs)
    with pytest.raises(TraceError, match=message) as info:
        load_trace(_write(tmp_path / "bad.jsonl", recs))
    assert "\n" not in str(info.value)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(TraceError, match="does not exist"):
        load_trace(tmp_path / "missing.jsonl")
    with pytest.raises(TraceError, match=r"ends in \.jsonl"):
        load_trace(tmp_path / "trace.json")
    (tmp_path / "dir.jsonl").mkdir()
    with pytest.raises(TraceError, match="is a folder"):
        load_trace(tmp_path / "dir.jsonl")
    (tmp_path / "empty.jsonl").write_text("")
    with pytest.raises(TraceError, match="empty"):
        load_trace(tmp_path / "empty.jsonl")
    (tmp_path / "corrupt.jsonl").write_text('{"type": "header"}\n{not json\n')
    with pytest.raises(TraceError, match="line 2 is not valid JSON"):
        load_trace(tmp_path / "corrupt.jsonl")
    (tmp_path / "binary.jsonl").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(TraceError):
        load_trace(tmp_path / "binary.jsonl")
    with pytest.raises(TraceError, match="empty"):
        replay_from_records([])
