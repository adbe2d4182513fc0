"""Traces of episodes with blur that grows with distance: recorded distances, re-rendered images."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlmsearch.config import Preset, get_preset
from vlmsearch.episode import TRACE_DIGEST_DIGITS, EpisodeResult, run_episode, write_trace
from vlmsearch.records import QueryRecord
from vlmsearch.replay import load_trace, query_images
from vlmsearch.util import image_digest
from vlmsearch.world.simulator import World

SLOPED = get_preset("quick").with_overrides(blur={"distance_slope": 0.5})


@pytest.fixture(scope="module")
def sloped_episode() -> EpisodeResult:
    res = run_episode(SLOPED, "eig", {"alpha": 0.5, "beta": 0.5}, 2, record_trace=True)
    assert res.trace is not None and res.vlm_queries >= 2
    return res


def test_queries_record_their_viewing_distance(sloped_episode: EpisodeResult) -> None:
    assert sloped_episode.trace is not None
    world = World(SLOPED, 2)
    queries = [(step.position, q) for step in sloped_episode.trace for q in step.queries]
    for pos, q in queries:
        d = max(abs(q.cell[0] - pos[0]), abs(q.cell[1] - pos[1]))
        assert q.distance == d
        base = world.view(q.cell, q.query_index)[1]
        assert q.blur == min(1.0, base + 0.5 * d)
    assert any(q.distance >= 1 for _, q in queries)


def test_a_trace_with_distances_replays_its_images(
    sloped_episode: EpisodeResult, tmp_path: Path
) -> None:
    path = write_trace(sloped_episode, tmp_path / "sloped.jsonl")
    rep = load_trace(path)
    imgs = query_images(rep)
    assert imgs.note is None and len(imgs.images) == imgs.n_queries > 0
    world = World(Preset.from_dict(rep.preset), rep.header.seed)
    far = 0
    for t, step in enumerate(rep.steps):
        for k, q in enumerate(step.queries):
            image = imgs.get(t, k)
            assert image is not None and image_digest(image, TRACE_DIGEST_DIGITS) == q.image_sha256
            if q.distance >= 1 and q.blur != world.view(q.cell, q.query_index)[1]:
                # re-rendered at distance 0 the image would not match its digest
                assert image_digest(world.view(q.cell, q.query_index)[0]) != q.image_sha256
                far += 1
    assert far > 0
    # a trace whose distances were lost cannot reproduce those images
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    for rec in recs[1:]:
        for q in rec["queries"]:
            q.pop("distance")
    stripped = tmp_path / "stripped.jsonl"
    stripped.write_text("".join(json.dumps(r) + "\n" for r in recs))
    lost = query_images(load_trace(stripped))
    assert lost.note is not None and len(lost.images) == imgs.n_queries - far


def test_query_records_without_a_distance_read_as_distance_zero() -> None:
    q = QueryRecord.from_dict({"cell": [1, 2], "query_index": 0})
    assert q.distance == 0 and q.to_dict()["distance"] == 0
    assert QueryRecord.from_dict(QueryRecord((1, 2), distance=2).to_dict()).distance == 2
    with pytest.raises(ValueError, match="distance"):
        QueryRecord.from_dict({"cell": [1, 2], "distance": -1})
