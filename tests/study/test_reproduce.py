from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

import vlmsearch.study.reproduce as rp
from vlmsearch.cli import main
from vlmsearch.errors import ConfigError
from vlmsearch.study.reproduce import ReproducePlan, ReproduceSize, reproduce

#: Small enough for a test, large enough for every stage to have data (fit, bins, trials).
TINY = ReproduceSize(calibration_targets=60, interface_targets=6, trials=1, n_boot=20)
FAST = {"preset": "quick", "executor": "serial", "progress": False}


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def _report_without_timings(path: Path) -> list[str]:
    return [ln for ln in path.read_text(encoding="utf-8").splitlines() if "wall time" not in ln]


def test_library_writes_the_files_the_cli_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(rp, "QUICK", TINY)  # what `--quick` picks, read at call time
    cli_out, lib_out = tmp_path / "cli", tmp_path / "lib"
    argv = ["reproduce", "--quick", "--preset", "quick", "--executor", "serial"]
    assert main([*argv, "--no-progress", "--out", str(cli_out)]) == 0
    printed = capsys.readouterr().out

    stages: list[str] = []
    res = reproduce(lib_out, quick=True, on_stage=stages.append, **FAST)

    assert _files(lib_out) == _files(cli_out)
    for name in ("calibration.json", "report.md", "interface/metrics.csv", "search/trials.csv"):
        assert (lib_out / name).is_file(), name
    for name in ("interface/metrics.csv", "search/trials.csv"):
        assert (lib_out / name).read_bytes() == (cli_out / name).read_bytes(), name
    timing = ["plan_ms_median"]  # measured wall time
    sa = pd.read_csv(cli_out / "search/summary.csv").drop(columns=timing)
    assert sa.equals(pd.read_csv(lib_out / "search/summary.csv").drop(columns=timing))
    a = pd.read_parquet(cli_out / "interface/answers.parquet").drop(columns="latency_s")
    b = pd.read_parquet(lib_out / "interface/answers.parquet").drop(columns="latency_s")
    assert a.equals(b)
    ca = json.loads((cli_out / "calibration.json").read_text())
    cb = json.loads((lib_out / "calibration.json").read_text())
    assert {k for k in ca.keys() | cb.keys() if ca.get(k) != cb.get(k)} <= {"created"}
    assert _report_without_timings(lib_out / "report.md") == _report_without_timings(
        cli_out / "report.md"
    )
    assert "- **mode**: quick" in (lib_out / "report.md").read_text(encoding="utf-8")

    # what the CLI prints comes from the result
    assert stages == [ln for ln in printed.splitlines() if ln.startswith("[")]
    assert stages[0] == f"[1/3] calibration (direct-score, {TINY.calibration_targets} targets)"
    assert res.usage in printed
    assert f"wrote {cli_out}/report.md (total " in printed
    assert res.report_path == lib_out / "report.md"
    assert res.calibration_path == lib_out / "calibration.json"
    assert set(res.timings) == {"calibration", "interface_study", "search_study", "total"}
    assert res.timings["total"] >= res.timings["search_study"] >= 0
    assert len(res.summary) == 7 and set(res.search_study.trials["trial"]) == {0}


def test_size_overrides_quick_and_full(tmp_path: Path) -> None:
    res = reproduce(tmp_path, size=TINY, **FAST)
    text = res.report_path.read_text(encoding="utf-8")
    assert "- **mode**: custom (60 calibration targets, 6 interface-study targets" in text
    assert res.interface_study.config["n_targets"] == TINY.interface_targets
    assert res.calibration.metadata["n"] == TINY.calibration_targets


def test_confirm_sees_the_plan_and_can_stop_before_any_query(tmp_path: Path) -> None:
    seen: list[ReproducePlan] = []

    class Stop(Exception):
        pass

    def confirm(plan: ReproducePlan) -> None:
        seen.append(plan)
        raise Stop

    with pytest.raises(Stop):
        reproduce(tmp_path, size=TINY, trials=3, confirm=confirm, **FAST)
    (plan,) = seen
    assert plan.search_trials == 3 * 7 and plan.interface == "direct-score"
    assert plan.interface_plan.n_queries == 2 * TINY.interface_targets * 6  # blurred + sharp
    assert not (tmp_path / "calibration.json").exists()


def test_unknown_backend_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown backend 'nope'"):
        reproduce(tmp_path / "x", backend="nope", size=TINY, **FAST)
    assert not (tmp_path / "x").exists()
