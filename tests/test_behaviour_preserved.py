"""Architecture II keeps results: the interface study's metrics and a team study, byte for byte.

The fixtures under `tests/fixtures/arch2/` were written by the commands below on the
commit before the restructuring of issue 26 (one study engine, one episode loop, one
configuration, a grouped CLI). The paper study's trials have their own fixture
(`tests/study/test_paper_trials_unchanged.py`). The team trials are compared without the
wall-clock column `plan_ms_median`, which measures the machine (it moves to timing.csv),
and on the fixture's columns (the one trial record may add columns, never change these).
Every number here is fixed-order (`vlmsearch.numerics`), so the files are the same on
every machine.
"""

from __future__ import annotations

import csv
from pathlib import Path

from vlmsearch.cli import main

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "arch2"
WALL_CLOCK = {"plan_ms_median"}


def _rows(path: Path, columns: list[str] | None = None) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    keep = [c for c in (columns or list(rows[0])) if c not in WALL_CLOCK]
    return [{k: r[k] for k in keep} for r in rows]


def test_interface_study_metrics_are_byte_identical(tmp_path: Path) -> None:
    out = tmp_path / "iface"
    args = ["--preset", "quick", "--n-targets", "12", "--n-boot", "50", "--no-sharp-twin"]
    assert main(["interface-study", *args, "--no-progress", "--out", str(out)]) == 0
    got = (out / "metrics.csv").read_text()
    assert got == (FIXTURES / "interface_metrics.csv").read_text()


def test_calibration_file_is_identical(tmp_path: Path) -> None:
    """`calibrate` on the study engine writes the file it wrote before (fixture recorded on
    the commit before the elicitation studies moved onto the engine), bar its timestamp."""
    import json

    out = tmp_path / "cal.json"
    args = ["--preset", "quick", "--n-targets", "24", "--n-bins", "2", "--no-progress"]
    assert main(["study", "calibrate", *args, "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    got.pop("created")
    assert got == json.loads((FIXTURES / "calibration.json").read_text())


def test_stop_certificate_is_identical(tmp_path: Path) -> None:
    """`calibrate-stop` on the study engine writes the certificate it wrote before (fixture
    recorded on the commit before its episodes moved onto the engine), bar its wall clock."""
    import json

    out = tmp_path / "stop.json"
    args = ["--preset", "quick-wide-view", "--set", "search.t_max=80", "--planner", "coverage"]
    args += ["--episodes", "24", "--eps", "0.2", "--delta", "0.2", "--executor", "serial"]
    assert main(["study", "calibrate-stop", *args, "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    got["evidence"].pop("wall_s")
    assert got == json.loads((FIXTURES / "stop_calibration.json").read_text())


def test_team_study_is_byte_identical(tmp_path: Path) -> None:
    out = tmp_path / "team"
    args = ["--preset", "quick", "--robots", "1,2", "--sharing", "full,none"]
    args += ["--planning", "coordinated", "--seeds", "2", "--out", str(out)]
    assert main(["team-study", *args]) == 0
    want = _rows(FIXTURES / "team_trials.csv")
    assert _rows(out / "trials.csv", list(want[0])) == want
    assert (out / "summary.csv").read_text() == (FIXTURES / "team_summary.csv").read_text()
