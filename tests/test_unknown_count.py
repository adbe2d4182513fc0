"""The candidate-count settings end to end: variable-N worlds, the three modes from the
library and the CLI, the assumed:K rule past K, and every bad input the issue names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlmsearch.belief import SemanticBelief
from vlmsearch.cli import main
from vlmsearch.config import WorldConfig, apply_overrides, get_preset
from vlmsearch.episode import run_episode
from vlmsearch.errors import ConfigError
from vlmsearch.world import PAPER_VOCABULARY, parse_description
from vlmsearch.world.scenario import generate_scenario, is_hard_distractor


def test_fixed_count_worlds_are_unchanged_and_a_range_varies_n() -> None:
    fixed = WorldConfig(n_candidates=10)
    same = WorldConfig(n_candidates=10, n_candidates_range=None)
    for seed in range(5):
        a = generate_scenario(fixed, np.random.default_rng(seed)).to_dict()
        b = generate_scenario(same, np.random.default_rng(seed)).to_dict()
        assert a == b
    ranged = WorldConfig(n_candidates_range=(6, 14))
    counts = set()
    for seed in range(30):
        s = generate_scenario(ranged, np.random.default_rng(seed))
        counts.add(len(s.candidates))
        assert 6 <= len(s.candidates) <= 14
        target = s.target.attribute_dict()
        assert sum(s.description.matches(c.attribute_dict()) for c in s.candidates) == 1
        others = [c for c in s.candidates if c.id != s.target_id]
        assert all(is_hard_distractor(c.attribute_dict(), target, s.description) for c in others)
    assert len(counts) >= 5
    again = generate_scenario(ranged, np.random.default_rng(3)).to_dict()
    assert again == generate_scenario(ranged, np.random.default_rng(3)).to_dict()


@pytest.mark.parametrize("mode", ["known", "assumed:4", "assumed:9", "unknown"])
def test_every_mode_runs_from_the_library_deterministically(mode: str) -> None:
    preset = apply_overrides(
        get_preset("quick"), [f"search.candidate_count={mode}", "search.t_max=60"]
    )
    a = run_episode(preset, "eig", {"alpha": 0.5, "beta": 0.5}, 2)
    b = run_episode(preset, "eig", {"alpha": 0.5, "beta": 0.5}, 2)
    assert (a.steps, a.converged, a.declared_id) == (b.steps, b.converged, b.declared_id)
    if mode == "assumed:4":  # six objects, told four: discoveries past K stay defined
        assert a.candidates_discovered <= 6


def test_assumed_k_past_k_raises_n_to_n_t() -> None:
    desc = parse_description("red striped triangle", PAPER_VOCABULARY)
    sem = SemanticBelief(PAPER_VOCABULARY, desc, 2, grow=True)
    q = {f.name: np.full(f.k, 1.0 / f.k) for f in PAPER_VOCABULARY}
    for i in range(5):
        sem.update((i, 0), q)
        _, pi, pi0 = sem.posterior()
        assert np.isfinite(pi).all() and pi.sum() + pi0 == pytest.approx(1.0)
    assert sem.n_effective == 5 and sem.posterior()[2] == 0.0  # nothing left undiscovered
    assert sem.entropy() == pytest.approx(np.log2(5))


BAD = {
    "assumed:0": ["search.candidate_count=assumed:0"],
    "assumed:-3": ["search.candidate_count=assumed:-3"],
    "assumed:x": ["search.candidate_count=assumed:x"],
    "mode": ["search.candidate_count=maybe"],
    "LO > HI": ["world.n_candidates_range=9,4"],
    "LO < 1": ["world.n_candidates_range=0,4"],
    "poisson 0": ["search.count_prior=poisson:0"],
    "poisson < 0": ["search.count_prior=poisson:-2"],
    "support too small": ["search.candidate_count=unknown", "search.count_prior=uniform:1,4"],
    "support < range": [
        "search.candidate_count=unknown",
        "search.count_prior=uniform:1,8",
        "world.n_candidates_range=4,9",
    ],
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_count_input_is_a_config_error(case: str) -> None:
    with pytest.raises(ConfigError):
        apply_overrides(get_preset("quick"), BAD[case])


@pytest.mark.parametrize("command", ["episode", "search-study", "count-study"])
@pytest.mark.parametrize("case", list(BAD))
def test_bad_count_input_is_one_line_exit_2_nothing_written(
    command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = {
        "episode": ["episode", "--preset", "quick", "--trace", str(out / "t.jsonl")],
        "search-study": ["search-study", "--preset", "quick", "--out", str(out)],
        "count-study": ["count-study", "--preset", "quick", "--out", str(out)],
    }[command]
    sets = [x for s in BAD[case] for x in ("--set", s)]
    assert main([*argv, *sets]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vlmsearch: error: "), lines
    assert list(tmp_path.iterdir()) == []


def test_count_study_rejects_bad_modes_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    for extra in (["--modes", "known,assumed:0"], ["--truths", "6,x"], ["--truths", "0,6"]):
        assert main(["count-study", "--preset", "quick", "--out", str(out), *extra]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vlmsearch: error: "), lines
    assert list(tmp_path.iterdir()) == []


def test_count_study_runs_small(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cs"
    argv = ["count-study", "--preset", "quick", "--trials", "1", "--truths", "4,6"]
    argv += ["--modes", "known,unknown", "--calibration-targets", "50", "--workers", "1"]
    argv += ["--set", "search.count_prior=poisson:5", "--set", "search.t_max=40"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    text = (out / "report.md").read_text()
    assert "| 4 | known |" in text and "| 6 | unknown |" in text
    assert (out / "count_study.png").stat().st_size > 0
    cells = (out / "cells.csv").read_text().splitlines()
    assert len(cells) == 5  # header + 2 N × 2 modes
