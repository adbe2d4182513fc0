"""The one validator of a single-robot episode trace, beyond the record layout `records` checks.

`check_replay` runs whenever a `Replay` is made (`Replay.__post_init__`), so the HTML
viewer, the GIF/MP4 and the query images all read a trace it passed: every header field
a replay shows or computes with (the preset's grid, sensor and stop settings, the planner
parameters, the task, the ground truth, the result) and every step value's range (π and
distributions in [0, 1], moves of one cell, distributions shaped like the vocabulary).
Fields no consumer reads (other preset settings, extra result entries) are only carried
into the page's configuration dump, where they are text.

On a map (the header's ``map``, checked and decoded by `records`), the grid is the map's and
every cell the trace places something on — the start, the candidates, the robot's cells,
detections, queried and posterior cells, the chosen paths, the declared cell — must be a
free cell of the plan: a robot inside a wall is a corrupt trace.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from vlmsearch.records import MAX_SIDE, StepRecord, TraceError, TraceHeader
from vlmsearch.replay.schema import (
    boolean,
    cell,
    integer,
    mapping,
    optional,
    probability,
    sequence,
    text,
    trace_number,
)
from vlmsearch.world.floorplan import FloorPlan

__all__ = ["check_header", "check_on_free", "check_scenario", "check_steps"]

_RESULT_BOOLS = ("converged", "correct", "target_seen")
_RESULT_COUNTS = (
    "steps",
    "candidates_discovered",
    "vlm_queries",
    "failed_queries",
    "vlm_requests",
    "prompt_tokens",
    "completion_tokens",
    "vlm_retries",
)
_RESULT_NUMBERS = ("plan_ms_median", "plan_ms_max", "plan_ms_total", "vlm_wait_s")
_RESULT_TEXTS = ("planner", "preset", "interface")


def check_header(h: TraceHeader) -> tuple[int, int]:
    """Check the header's fields (see the module docstring); returns the grid (W, H)."""
    shape = _check_preset(h.preset, h.shape)
    _check_params(h.planner_params)
    n_cells = shape[0] * shape[1]
    plan = h.floor_plan
    task = h.task
    if task is not None:
        _check_task(task, shape, n_cells)
        if task.get("start") is not None:
            check_on_free(plan, [task["start"]], "task.start")
    if h.scenario is not None:
        check_scenario(h.scenario, shape, n_cells)
        cands = h.scenario["candidates"]
        check_on_free(plan, [[c["x"], c["y"]] for c in cands], "a scenario candidate")
    if h.result is not None:
        _check_result(h.result, shape)
        if h.result.get("declared_cell") is not None:
            check_on_free(plan, [h.result["declared_cell"]], "result.declared_cell")
    return shape


def check_on_free(plan: FloorPlan | None, cells: Sequence[Any], what: str) -> None:
    """Every cell of `cells` (already checked on the grid) is free on `plan` (None: the
    open grid, nothing to check)."""
    if plan is None:
        return
    for c in cells:
        if not plan.free[int(c[0]), int(c[1])]:
            raise TraceError(f"{what} ({int(c[0])}, {int(c[1])}) is a wall of map {plan.name!r}")


def _check_preset(preset: Mapping[str, Any], grid: tuple[int, int]) -> tuple[int, int]:
    optional(preset, "name", text, "preset.name")
    for section in ("world", "sensor", "blur", "search", "vlm", "team"):
        optional(preset, section, mapping, f"preset.{section}")
    world = preset["world"]
    integer(world["width"], "preset.world.width", 1, MAX_SIDE)
    integer(world["height"], "preset.world.height", 1, MAX_SIDE)
    w, h = grid  # the preset's, or the map's on a map
    optional(world, "n_candidates", integer, "preset.world.n_candidates", 1, w * h)
    optional(world, "map", text, "preset.world.map")
    optional(world, "vocabulary", text, "preset.world.vocabulary")
    optional(world, "description", text, "preset.world.description")
    optional(world, "image_size", integer, "preset.world.image_size", 16, 512)
    sensor = preset.get("sensor") or {}
    optional(sensor, "radius", integer, "preset.sensor.radius", 0, MAX_SIDE)
    for k in ("p_detect", "p_false_alarm"):
        optional(sensor, k, probability, f"preset.sensor.{k}")
    search = preset.get("search") or {}
    optional(search, "eta", trace_number, "preset.search.eta", 0.0, 1.0)
    optional(search, "t_max", integer, "preset.search.t_max", 1)
    optional(search, "horizon", integer, "preset.search.horizon", 1, 10)
    optional(search, "interface", text, "preset.search.interface")
    return (w, h)


def _check_params(params: Mapping[str, Any]) -> None:
    for k, v in params.items():
        text(k, "planner_params key")
        if k in ("alpha", "beta"):
            trace_number(v, f"planner_params.{k}")
        elif k == "horizon":
            integer(v, "planner_params.horizon", 1, 7)
        elif v is not None and not isinstance(v, str | int | float):
            raise TraceError(f"planner_params.{k} is not a number or a string")
        elif isinstance(v, str):
            text(v, f"planner_params.{k}")
        elif isinstance(v, float):
            trace_number(v, f"planner_params.{k}")


def _check_task(task: Mapping[str, Any], shape: tuple[int, int], n_cells: int) -> None:
    if task.get("shape") is not None and list(sequence(task["shape"], "task.shape")) != list(shape):
        raise TraceError(f"task.shape {task['shape']!r:.40} is not the preset's grid")
    optional(task, "start", cell, "task.start", shape)
    integer(task["n_total"], "task.n_total", 0, n_cells)
    optional(task, "description_text", text, "task.description_text")
    vocab = mapping(task["vocabulary"], "task.vocabulary")
    optional(vocab, "name", text, "task.vocabulary.name")
    families = families_of(vocab["families"], "task.vocabulary.families")
    for a, v in mapping(task["description"], "task.description").items():
        text(v, f"task.description.{text(a, 'task.description key')}")
        if a not in families:
            raise TraceError(f"task.description names {a!r:.40}, not a vocabulary attribute")
    if task.get("description_weights") is not None:
        for a, ws in mapping(task["description_weights"], "task.description_weights").items():
            for v, x in mapping(ws, f"task.description_weights.{text(a, 'attribute')}").items():
                trace_number(x, f"task.description_weights.{a}.{text(v, 'value')}", 0.0)


def families_of(x: Any, what: str) -> dict[str, list[str]]:
    """A vocabulary's families: attribute -> its distinct, non-empty list of value names."""
    out: dict[str, list[str]] = {}
    for a, vals in mapping(x, what).items():
        name = f"{what}.{text(a, f'{what} key')}"
        vs = [text(v, name) for v in sequence(vals, name, 10_000)]
        if not vs or len(set(vs)) != len(vs):
            raise TraceError(f"{name} is empty or repeats a value")
        out[a] = vs
    if not out:
        raise TraceError(f"{what} is empty")
    return out


def check_scenario(sc: Mapping[str, Any], shape: tuple[int, int], n_cells: int) -> None:
    sc = mapping(sc, "scenario")
    for k, side in (("width", shape[0]), ("height", shape[1])):
        if integer(sc.get(k), f"scenario.{k}") != side:
            raise TraceError(f"scenario.{k} {sc[k]} is not the preset's grid")
    optional(sc, "vocabulary", text, "scenario.vocabulary")
    optional(sc, "description", text, "scenario.description")
    cands = sequence(sc.get("candidates"), "scenario.candidates", n_cells)
    for i, c in enumerate(cands):
        c = mapping(c, f"scenario candidate {i}")
        if integer(c.get("id"), f"scenario candidate {i} id") != i:
            raise TraceError(f"scenario candidate {i} has id {c['id']}: ids must be 0, 1, ...")
        cell([c.get("x"), c.get("y")], f"scenario candidate {i} cell", shape)
        for a, v in mapping(c.get("attributes"), f"scenario candidate {i} attributes").items():
            text(v, f"scenario candidate {i} attribute {text(a, 'attribute name')}")
        if c.get("style") is not None:
            for v in sequence(c["style"], f"scenario candidate {i} style", 16):
                trace_number(v, f"scenario candidate {i} style")
    integer(sc.get("target_id"), "scenario.target_id", 0, len(cands) - 1)


def _check_result(res: Mapping[str, Any], shape: tuple[int, int]) -> None:
    res = mapping(res, "result")
    for k in _RESULT_BOOLS:
        optional(res, k, boolean, f"result.{k}")
    for k in _RESULT_COUNTS:
        optional(res, k, integer, f"result.{k}", 0)
    for k in ("declared_id", "target_id", "seed"):
        optional(res, k, integer, f"result.{k}")
    for k in _RESULT_NUMBERS:
        optional(res, k, trace_number, f"result.{k}", 0.0)
    optional(res, "declared_probability", probability, "result.declared_probability")
    for k in _RESULT_TEXTS:
        optional(res, k, text, f"result.{k}")
    optional(res, "declared_cell", cell, "result.declared_cell", shape)
    optional(res, "planner_params", mapping, "result.planner_params")


def check_steps(
    steps: Sequence[StepRecord],
    families: Mapping[str, Sequence[str]],
    plan: FloorPlan | None = None,
) -> None:
    """Ranges of every step (the layout `records` checked), and on a map every cell free;
    `TraceError` names the line."""
    for t, s in enumerate(steps):
        try:
            _check_step(s, families)
            if plan is not None:
                _check_free(s, plan)
        except TraceError as exc:
            raise TraceError(f"line {t + 2}: {exc}") from None


def _check_free(s: StepRecord, plan: FloorPlan) -> None:
    check_on_free(plan, [s.position], "position")
    check_on_free(plan, s.detections, "detection")
    check_on_free(plan, s.object_cells, "object cell")
    check_on_free(plan, [q.cell for q in s.queries], "query cell")
    check_on_free(plan, [c for c, _ in s.posterior.candidates], "posterior cell")
    check_on_free(plan, s.path or (), "path cell")
    for r in s.robots or ():
        check_on_free(plan, [r.position], "a robot position")
        check_on_free(plan, r.detections, "a robot detection")
        check_on_free(plan, r.path or (), "a robot path cell")


def _check_step(s: StepRecord, families: Mapping[str, Sequence[str]]) -> None:
    trace_number(s.H_sp, "H_sp", 0.0)
    trace_number(s.H_sem, "H_sem", 0.0)
    for c, p in s.posterior.candidates:
        probability(p, f"posterior pi of {c}")
    probability(s.posterior.undiscovered, "posterior undiscovered")
    if s.move is not None and not all(-1 <= v <= 1 for v in s.move):
        raise TraceError(f"move {list(s.move)} is not a move to a neighbouring cell")
    if s.plan_ms is not None:
        trace_number(s.plan_ms, "plan_ms", 0.0)
    for q in s.queries:
        if q.blur is not None:
            probability(q.blur, "query blur")
        for what, dist in (("distributions", q.distributions), ("fused belief", q.fused)):
            for a, ps in (dist or {}).items():
                if a not in families or len(ps) != len(families[a]):
                    raise TraceError(f"query {what} for {a!r:.40} do not fit the vocabulary")
                for p in ps:
                    probability(p, f"query {what}")
        for a, w in (q.weights or {}).items():
            if a not in families:
                raise TraceError(f"query weight for {a!r:.40}, not a vocabulary attribute")
            trace_number(w, "query weight", 0.0)
        if q.error is not None:
            text(q.error, "query error")
        if q.image_sha256 is not None and not (
            len(q.image_sha256) <= 128 and all(ch in "0123456789abcdef" for ch in q.image_sha256)
        ):
            raise TraceError("query image_sha256 is not a hex digest")
