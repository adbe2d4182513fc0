"""docs/scale/ceiling.py: the oracle looks a timed-out trial left untaken (scale study)."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

from vlmsearch.config import get_preset
from vlmsearch.study.conditions import parse_conditions
from vlmsearch.study.search_study import run_search_study

SCRIPT = Path(__file__).resolve().parents[2] / "docs" / "scale" / "ceiling.py"


def test_ceiling_re_runs_the_timeouts_and_takes_the_looks_left(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("ceiling", SCRIPT)
    assert spec is not None and spec.loader is not None
    ceiling = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ceiling)
    preset = get_preset("quick").with_overrides(search={"t_max": 12})
    conds = parse_conditions("eig,eig:alpha=0.75:beta=0.25")
    study = run_search_study(
        preset, conds, tmp_path / "s", trials=3, executor="serial", progress=False, plot=False
    )
    timeouts = study.trials[study.trials.failure_class.str.startswith("timeout")]
    assert len(timeouts) >= 2  # 12 steps on the quick world: most trials time out
    out = tmp_path / "ceiling.csv"
    ceiling.main([str(study.out_dir), "--out", str(out)])  # exits if a re-run differs
    rows = list(csv.DictReader(out.open()))
    assert [(r["condition"], int(r["seed"])) for r in rows] == [
        (c, int(s)) for c, s in zip(timeouts.condition, timeouts.seed, strict=True)
    ]
    found = [r for r in rows if int(r["discovered"]) > 0]
    assert found  # some timeout found a candidate: its looks left are taken
    for r in rows:
        assert int(r["steps"]) == 12
        assert (int(r["oracle_queries"]) > 0) == (r in found)  # 12 steps: looks are left
        assert float(r["pi_max_oracle"]) >= float(r["pi_end"])
        assert r["reaches_eta"] == str(float(r["pi_max_oracle"]) >= 0.95)
