"""Shared replay fixtures: one short converged episode, run once per test session."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from vlmsearch.config import get_preset
from vlmsearch.episode import EpisodeResult, run_episode, write_trace

QUICK = get_preset("quick")


@pytest.fixture(scope="session")
def episode() -> EpisodeResult:
    """A quick-preset EIG episode with discoveries and VLM queries."""
    res = run_episode(QUICK, "eig", {"alpha": 0.5, "beta": 0.5}, 2, record_trace=True)
    assert res.trace is not None and res.vlm_queries >= 2 and res.candidates_discovered >= 2
    return res


@pytest.fixture(scope="session")
def trace_file(episode: EpisodeResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_trace(episode, tmp_path_factory.mktemp("trace") / "episode.jsonl")


def used_cells(records: list[dict]) -> set[tuple[int, int]]:
    """Every cell a trace's records place something on (start, candidates, robot, paths...)."""
    head, steps = records[0], records[1:]
    used = {(c["x"], c["y"]) for c in head["scenario"]["candidates"]}
    for s in steps:
        cells = [s["position"], *s["detections"], *s["object_cells"], *(s["path"] or [])]
        cells += [q["cell"] for q in s["queries"]] + [
            c["cell"] for c in s["posterior"]["candidates"]
        ]
        for r in s.get("robots") or []:
            cells += [r["position"], *r["detections"], *(r["path"] or [])]
        used |= {(int(c[0]), int(c[1])) for c in cells}
    return used


def walled_records(records: list[dict], name: str = "test:walled") -> list[dict]:
    """The trace `records` on a floor plan whose walls avoid every cell the trace uses (a
    wall on every third untouched cell), with the header's ``map`` entry."""
    import numpy as np

    from vlmsearch.records import map_entry
    from vlmsearch.world.floorplan import FloorPlan

    head = dict(records[0])
    w, h = head["preset"]["world"]["width"], head["preset"]["world"]["height"]
    used = used_cells(records)
    free = np.ones((w, h), dtype=bool)
    for x in range(w):
        for y in range(h):
            if (x, y) not in used and (2 * x + y) % 3 == 0:
                free[x, y] = False
    assert not free.all()
    head["map"] = map_entry(FloorPlan(free, 0.25, (-1.0, 2.0, 0.0), name))
    return [head, *records[1:]]


@pytest.fixture(scope="session")
def walled_trace(episode: EpisodeResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The quick episode's trace on a floor plan with walls it never touches."""
    import json

    from vlmsearch.episode import trace_records

    records = walled_records(json.loads(json.dumps(trace_records(episode))))
    out = tmp_path_factory.mktemp("walled") / "walled.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return out


#: A floor plan of four rooms joined by doors (text map: '#' wall, '.' free, top row first).
ROOMS = """\
##############
#......#.....#
#......#.....#
#............#
#......#.....#
####.#####.###
#......#.....#
#......#.....#
#............#
#......#.....#
##############
"""


@pytest.fixture(scope="session")
def rooms_preset(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The quick preset on the four-room text map."""
    path = tmp_path_factory.mktemp("maps") / "rooms.txt"
    path.write_text(ROOMS, encoding="utf-8")
    return QUICK.with_overrides(world={"map": str(path)})


def run_on_map(preset: Any, seed: int) -> EpisodeResult:
    """A recorded episode of the (wall-aware) random planner on `preset`'s map: these tests
    are about recording and drawing a map episode, not about a planner."""
    return run_episode(preset, "random", {}, seed, record_trace=True)


@pytest.fixture(scope="session")
def map_episode(rooms_preset: Any) -> EpisodeResult:
    res = run_on_map(rooms_preset, 3)
    assert res.trace is not None and res.steps > 20 and res.candidates_discovered >= 2
    return res


@pytest.fixture(scope="session")
def map_trace(map_episode: EpisodeResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_trace(map_episode, tmp_path_factory.mktemp("maptrace") / "episode.jsonl")


@pytest.fixture(scope="session")
def walled_team_records() -> list[dict]:
    """A recorded two-robot quick episode's trace records on a plan with walls around the
    cells the team used (`walled_records`)."""
    import json

    from vlmsearch.episode import trace_records

    res = run_episode(QUICK.with_overrides(team={"robots": 2}), "eig", {}, 1, record_trace=True)
    return walled_records(json.loads(json.dumps(trace_records(res))))
