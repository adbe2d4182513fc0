"""Restructuring keeps results: the first version's paper study, row for row.

`tests/fixtures/paper_trials_v0.1.csv` is `vlmsearch search-study --preset paper` (seven
conditions x 40 trials, seed 0, default observation model) as written by vlmsearch 0.1.0
before the architecture step (environment API, registries, typed traces). That setting is
the `wide-view` preset now (`paper` is the fitted regime). Trial i depends
only on (condition, seed 0 + i), so the first trials of a fresh run must reproduce the
recorded rows byte for byte.

Recorded again once (issue 25) under the fixed-order numerics (`vlmsearch.numerics`): the
first recording held the recording CPU's BLAS summation order in 66 of its 280 rows (all EIG
conditions; rates equal). The file is now the same on every machine — the same 280 rows
under OpenBLAS's Haswell, Sandybridge and Prescott kernels and without numpy's AVX2 level.
"""

from __future__ import annotations

from pathlib import Path

from vlmsearch.config import get_preset
from vlmsearch.study.conditions import PAPER_CONDITIONS
from vlmsearch.study.search_study import run_search_study

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "paper_trials_v0.1.csv"
N = 3


def test_paper_trials_are_byte_identical_to_the_recorded_study(tmp_path: Path) -> None:
    run_search_study(
        get_preset("wide-view"),
        PAPER_CONDITIONS,
        tmp_path,
        trials=N,
        executor="serial",
        progress=False,
        plot=False,
    )
    header, *rows = FIXTURE.read_text().splitlines()
    want = [header] + [r for r in rows if int(r.split(",")[1]) < N]
    got = (tmp_path / "trials.csv").read_text().splitlines()
    assert got == want
