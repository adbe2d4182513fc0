"""The query-policy study on a tiny setting: its table, report and figure, costs, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.config import get_preset
from vlmsearch.errors import ConfigError
from vlmsearch.study import query_study as qs
from vlmsearch.vlm.embedded import IMAGE_TOKENS
from vlmsearch.vlm.pricing import image_prompt_tokens, price_for


def test_tiny_study_writes_its_table_and_figure(tmp_path: Path) -> None:
    policies = ["every", "selective:tau=0.03", "budget:k=1"]
    res = qs.run_query_study(
        get_preset("quick"),
        tmp_path,
        trials=2,
        policies=policies,
        conditions=["eig:alpha=0.5:beta=0.5", "eig:alpha=0:beta=1"],
        executor="serial",
        progress=False,
    )
    for name in ("query_trials.csv", "query_summary.csv", "query_report.md", "query_frontier.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    for key in ("every", "selective-tau=0.03", "budget-k=1"):
        assert (tmp_path / "policies" / key / "trials.csv").exists()
    s = pd.read_csv(tmp_path / "query_summary.csv")
    assert len(s) == 6 and set(s["policy"]) == {"every", "selective-tau=0.03", "budget-k=1"}
    every = s[s["policy"] == "every"]
    assert np.allclose(every["queries_reduction"], 0.0) and np.allclose(every["d_correct_pp"], 0)
    for col in ("converged", "correct"):
        assert ((s[f"{col}_lo"] <= s[f"{col}_rate"]) & (s[f"{col}_rate"] <= s[f"{col}_hi"])).all()
    assert ((s["queries_lo"] <= s["queries_mean"]) & (s["queries_mean"] <= s["queries_hi"])).all()
    assert (s["cost_usd_mean"] > 0).all() and (s["n"] == 2).all()
    report = (tmp_path / "query_report.md").read_text()
    assert sum(line.startswith("|") for line in report.splitlines()) == 2 + 6  # + header, rule
    assert len(res.trials) == 12 and res.figure == tmp_path / "query_frontier.png"
    again = qs.run_query_study(  # resumes: nothing new, the same table
        get_preset("quick"), tmp_path, trials=2, policies=policies,
        conditions=["eig:alpha=0.5:beta=0.5", "eig:alpha=0:beta=1"], executor="serial",
        progress=False, plot=False,
    )  # fmt: skip
    pd.testing.assert_frame_equal(again.summary, res.summary)


def test_cost_bills_images_at_the_models_rate() -> None:
    got = qs.cost_usd(np.array([1000]), np.array([100]), np.array([2]), "gpt-4o-mini")
    price = price_for("gpt-4o-mini")
    assert price is not None
    prompt = 1000 + 2 * (image_prompt_tokens("gpt-4o-mini") - IMAGE_TOKENS)
    assert got[0] == pytest.approx((prompt * 0.15 + 100 * 0.60) / 1e6)
    with pytest.raises(ConfigError):
        qs.cost_usd(np.zeros(1), np.zeros(1), np.zeros(1), "no-such-model")


@pytest.mark.parametrize(
    "policies", [["nope"], ["selective:tau=-1"], ["budget:k=0"], [], ["every", "every"]]
)
def test_bad_policies_fail_before_anything_is_written(tmp_path: Path, policies: list[str]) -> None:
    out = tmp_path / "out"
    with pytest.raises(ConfigError):
        qs.run_query_study(get_preset("quick"), out, trials=1, policies=policies, progress=False)
    assert not out.exists()


def test_the_cli_default_policies_are_the_studys() -> None:
    # one list: the CLI's default (None) is the study's own constant, not a copy of it
    import inspect

    from vlmsearch.cli import query

    assert not hasattr(query, "QUERY_POLICIES_STUDIED")
    assert inspect.signature(query.query_study).parameters["policies"].default.default is None
    assert "QUERY_POLICIES_STUDIED" in inspect.getsource(query.query_study)


def test_target_check_picks_selective_rows_within_the_bounds() -> None:
    s = pd.DataFrame(
        {
            "condition": ["eig-0.5-0.5"] * 3,
            "policy": ["every", "selective-tau=0.01", "selective-tau=0.1"],
            "queries_reduction": [0.0, 0.4, 0.6],
            "d_converged_pp": [0.0, -2.5, -15.0],
            "d_correct_pp": [0.0, -5.0, -15.0],
        }
    )
    assert list(qs.target_check(s)["policy"]) == ["selective-tau=0.01"]
