"""The baselines from the field: frontier (VLFM-style), greedy and pomdp-py POUCT."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.belief import SemanticBelief, SpatialBelief
from vlmsearch.cli import main
from vlmsearch.config import SensorConfig
from vlmsearch.errors import ConfigError
from vlmsearch.planning import AgentView, make_planner
from vlmsearch.planning.frontier import frontier_cells, frontier_value_map, unused_viewpoints
from vlmsearch.study.conditions import parse_condition
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.sensor import footprint_cells

DESC = parse_description("red striped triangle", PAPER_VOCABULARY)
SHAPE = (20, 20)


def view_at(model, position, *, n_total=10, prior=None):  # type: ignore[no-untyped-def]
    return AgentView(
        position=position,
        shape=SHAPE,
        step=0,
        spatial=SpatialBelief(SHAPE, n_total, 0.9, 0.02, prior=prior),
        semantic=SemanticBelief(PAPER_VOCABULARY, DESC, n_total, model.weight),
        queried_from={},
        sensor=SensorConfig(),
        observation_model=model,
        horizon=5,
    )


def answer(match: bool) -> dict[str, np.ndarray]:
    """A confident answer that the object is (or is not) a red striped triangle."""
    out = {}
    for fam in PAPER_VOCABULARY:
        q = np.full(fam.k, 0.02)
        want = DESC.as_dict().get(fam.name)
        idx = fam.index(want) if (match and want is not None) else (fam.k - 1)
        if not match and want is not None and idx == fam.index(want):
            idx = 0
        q[idx] = 1.0 - 0.02 * (fam.k - 1)
        out[fam.name] = q
    return out


def walk(planner, view, steps):  # type: ignore[no-untyped-def]
    """Run `planner` for `steps` moves seeing nothing; return the cells seen."""
    seen = np.zeros(SHAPE, dtype=bool)
    pos = view.position
    rng = np.random.default_rng(0)
    for step in range(steps):
        cells = footprint_cells(pos, SHAPE, 1)
        seen[cells[:, 0], cells[:, 1]] = True
        view.spatial.update(cells, np.zeros(len(cells), dtype=bool))
        move = planner.plan(dataclasses.replace(view, position=pos, step=step), rng).move
        pos = (pos[0] + move[0], pos[1] + move[1])
    return seen


# -- frontier ----------------------------------------------------------------------------


def test_value_map_and_frontier_cells() -> None:
    seen = np.zeros((5, 4), dtype=bool)
    assert frontier_cells(seen).all()  # nothing seen: everything is frontier
    seen[:2, :] = True
    front = frontier_cells(seen)
    assert front[2, :].all() and not front[3:, :].any() and not front[:2, :].any()
    v = frontier_value_map(seen, [(0, 1), (4, 3)], np.array([0.8, 0.1]), 0.04)
    assert v[0, 1] == 0.8 and v[4, 3] == 0.1 and v[1, 1] == 0.0 and v[3, 0] == 0.04


def test_frontier_explores_new_ground_every_step(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Nearest-frontier exploration sees new cells nearly every step (no dithering)."""
    planner = make_planner("frontier")
    seen = walk(planner, view_at(obs_model, (0, 0)), 60)
    assert seen.sum() >= 2.0 * 60  # ~2.15 measured: lanes 2 apart (a lawnmower: 3)
    again = walk(make_planner("frontier"), view_at(obs_model, (0, 0)), 60)
    assert (seen == again).all()  # deterministic


def test_frontier_relooks_at_a_compatible_candidate(obs_model) -> None:  # type: ignore[no-untyped-def]
    view = view_at(obs_model, (10, 10))
    view.semantic.update((13, 10), answer(True), 0.9)
    view = dataclasses.replace(view, queried_from={(13, 10): frozenset({(12, 10)})})
    res = make_planner("frontier").plan(view, np.random.default_rng(0))
    assert res.info["mode"] == 1.0 and res.move[0] == 1  # towards an unused viewpoint
    assert (res.info["goal_x"], res.info["goal_y"]) in unused_viewpoints(view, (13, 10))
    # evidence against it: explore instead (the nearest frontier, not the candidate)
    other = view_at(obs_model, (10, 10))
    other.semantic.update((13, 10), answer(False), 0.9)
    res = make_planner("frontier").plan(other, np.random.default_rng(0))
    assert res.info["mode"] == 0.0
    # out of reach: explore too
    far = make_planner("frontier", reach=1).plan(view, np.random.default_rng(0))
    assert far.info["mode"] == 0.0


def test_frontier_rejects_bad_parameters() -> None:
    for bad in ({"prior_value": 1.5}, {"relook": math.nan}, {"reach": 0}):
        with pytest.raises(ConfigError):
            make_planner("frontier", **bad)


# -- greedy ------------------------------------------------------------------------------


def test_greedy_heads_for_undiscovered_mass(obs_model) -> None:  # type: ignore[no-untyped-def]
    p = np.full(SHAPE, 1e-4)
    p[:3, :] = 0.05  # mass left only at x < 3
    res = make_planner("greedy").plan(
        view_at(obs_model, (10, 10), prior=p), np.random.default_rng(0)
    )
    assert res.move[0] == -1


def test_greedy_goes_to_an_uncertain_candidate(obs_model) -> None:  # type: ignore[no-untyped-def]
    view = view_at(obs_model, (10, 10))
    view.semantic.update((10, 13), answer(True), 0.5)
    res = make_planner("greedy").plan(view, np.random.default_rng(0))
    assert res.move[1] == 1  # towards the candidate's viewpoints
    assert res.info["value"] > 0.1  # an identity uncertainty in bits, not a cell's mass


# -- pouct -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [
        {"budget_ms": 0},
        {"budget_ms": -5},
        {"budget_ms": math.nan},
        {"max_depth": 0},
        {"max_depth": 2.5},
        {"num_sims": 0},
        {"exploration_const": math.nan},
        {"exploration_const": -1},
        {"discount": 1.5},
        {"alpha": 0, "beta": 0},
    ],
)
def test_pouct_rejects_bad_parameters(bad) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="pouct"):
        make_planner("pouct", **bad)


@pytest.mark.parametrize("spec", ["pouct:budget_ms=0", "pouct:max_depth=0", "pouct:budget_ms=nan"])
def test_pouct_bad_spec_is_one_line_exit_2(spec, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError):
        parse_condition(spec)
    out = tmp_path / "study"
    argv = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", spec,
            "--executor", "serial", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and ("pouct" in lines[0] or "'nan'" in lines[0]), lines
    assert not out.exists()  # checked before any file is written


def test_pouct_without_the_extra_names_it(monkeypatch, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setitem(sys.modules, "pomdp_py", None)  # import pomdp_py now fails
    with pytest.raises(ConfigError, match=r"optional extra 'pomdp'"):
        make_planner("pouct")
    out = tmp_path / "study"
    argv = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "pouct",
            "--executor", "serial", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "vlmsearch[pomdp]" in lines[0], lines


def test_pouct_with_fixed_simulations_is_deterministic(obs_model, make_view) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    view = make_view(obs_model, 4)
    a = make_planner("pouct", num_sims=80).plan(view, np.random.default_rng(7))
    b = make_planner("pouct", num_sims=80).plan(view, np.random.default_rng(7))
    assert a == b and a.info["sims"] == 80


def test_pouct_goes_for_information(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Explored all around except one side: the tree search heads for the unexplored side."""
    pytest.importorskip("pomdp_py")
    p = np.full(SHAPE, 1e-4)
    p[13:, :] = 0.025  # only x >= 13 is unexplored
    view = view_at(obs_model, (10, 10), prior=p)
    for seed in range(3):
        res = make_planner("pouct", num_sims=400).plan(view, np.random.default_rng(seed))
        assert res.move[0] == 1, (seed, res)
        assert res.info["value"] > 0


def test_pouct_values_looks_at_a_promising_candidate(obs_model) -> None:  # type: ignore[no-untyped-def]
    """Pure identity reward, nothing to discover: go image the candidate that may be it."""
    pytest.importorskip("pomdp_py")
    p = np.full(SHAPE, 1e-6)
    view = view_at(obs_model, (10, 10), n_total=2, prior=p)
    view.semantic.update((10, 13), answer(True), 0.3)
    view.semantic.update((2, 2), answer(False), 0.9)
    planner = make_planner("pouct", num_sims=400, alpha=0, beta=1)
    res = planner.plan(view, np.random.default_rng(0))
    assert res.move[1] == 1 and res.info["value"] > 0


# -- studies -------------------------------------------------------------------------------


def test_field_baselines_run_in_search_study_and_sweep(tmp_path: Path) -> None:
    pytest.importorskip("pomdp_py")
    short = ["--set", "search.t_max=12"]
    out = tmp_path / "study"
    argv = ["search-study", "--preset", "quick", "--trials", "2", "--conditions",
            "pouct:budget_ms=100,frontier,greedy", "--executor", "serial", "--no-progress",
            "--out", str(out), *short]  # fmt: skip
    assert main(argv) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert sorted(set(trials["condition"])) == ["frontier", "greedy", "pouct-budget_ms=100"]
    assert (trials["steps"] >= 1).all()
    sweep = tmp_path / "sweep"
    argv = ["sweep", "--preset", "quick", "--trials", "1", "--conditions",
            "pouct:num_sims=20,frontier", "--no-calibrate", "--executor", "serial",
            "--no-progress", "--out", str(sweep), "--grid", "sensor.p_detect=0.6,0.9",
            *short]  # fmt: skip
    assert main(argv) == 0
    cells = pd.read_csv(sweep / "trials.csv")
    assert set(cells["condition"]) == {"pouct-num_sims=20", "frontier"}
    assert len(cells) == 4


def weighted_view(model):  # type: ignore[no-untyped-def]
    """A view whose description accepts several colours (a weighted description, issue 15)."""
    desc = parse_description("red or blue striped triangle", PAPER_VOCABULARY)
    return dataclasses.replace(
        view_at(model, (10, 10)),
        semantic=SemanticBelief(PAPER_VOCABULARY, desc, 10, model.weight),
    )


def test_pouct_refuses_a_weighted_description(obs_model) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("pomdp_py")
    with pytest.raises(ConfigError, match="crisp descriptions only"):
        make_planner("pouct", num_sims=10).plan(weighted_view(obs_model), np.random.default_rng(0))


@pytest.mark.parametrize("name", ["frontier", "greedy"])
def test_value_planners_take_a_weighted_description(obs_model, name) -> None:  # type: ignore[no-untyped-def]
    res = make_planner(name).plan(weighted_view(obs_model), np.random.default_rng(0))
    assert res.move in {(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)} - {(0, 0)}
