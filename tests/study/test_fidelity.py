"""Held-out seed blocks (`study.fidelity`, `reproduce --blocks`): per block and pooled."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import vlmsearch.study.reproduce as rp
from vlmsearch.cli import main
from vlmsearch.errors import ConfigError
from vlmsearch.study.fidelity import (
    MAX_BLOCKS,
    POOLED,
    block_seed,
    check_blocks,
    fidelity_frame,
    fidelity_lines,
)
from vlmsearch.study.paper_table import paper_rows
from vlmsearch.study.reproduce import ReproduceSize

CONDS = ("random", "coverage", "eig-1-0", "eig-0.5-0.5", "eig-0-1")


def _block(first_seed: int, n: int, rng: np.random.Generator) -> pd.DataFrame:
    rows = []
    for cond in CONDS:
        for i in range(n):
            c = bool(rng.random() < 0.8)
            rows.append({"condition": cond, "trial": i, "seed": first_seed + i, "converged": c,
                         "correct": c and bool(rng.random() < 0.9),
                         "candidates_discovered": int(rng.integers(4, 10)),
                         "vlm_queries": int(rng.integers(8, 30))})  # fmt: skip
    return pd.DataFrame(rows)


def test_frame_has_every_block_and_the_held_out_ones_pooled() -> None:
    rng = np.random.default_rng(0)
    n = 20
    blocks = {b: _block(block_seed(0, b, n), n, rng) for b in range(3)}
    frame = fidelity_frame(blocks)
    assert list(dict.fromkeys(frame["block"])) == ["0", "1", "2", POOLED]
    one = frame[frame["block"] == "1"].set_index("number")
    ref = {r.name: r for r in paper_rows(blocks[1])}
    assert set(one.index) == set(ref)
    for name, r in ref.items():  # a block's rows are `paper_rows` of its trials
        assert one.loc[name, "ours"] == r.ours and one.loc[name, "inside"] == r.inside
        assert one.loc[name, "inside_strict"] == r.inside_strict
    pooled = frame[frame["block"] == POOLED].set_index("number")
    assert pooled.loc["random converged", "n"] == 2 * n  # blocks 1 and 2, not block 0
    both = pd.concat([blocks[1], blocks[2]])
    share = both[both.condition == "random"]["converged"].mean()
    assert np.isclose(pooled.loc["random converged", "ours"], share)
    assert set(frame[frame["block"] == "2"]["seeds"]) == {"40–59"}
    assert not (frame["inside_strict"].fillna(False) & ~frame["inside"].fillna(False)).any()
    text = "\n".join(fidelity_lines(frame))
    assert "| 0 (the run's own seeds) | 0–19 |" in text and f"| {POOLED} | 20–59 |" in text
    assert "strictly inside" in text


def test_blocks_are_checked() -> None:
    assert check_blocks(0) == 0 and check_blocks(MAX_BLOCKS) == MAX_BLOCKS
    for bad in (-1, MAX_BLOCKS + 1, True, 1.5, "2"):
        with pytest.raises(ConfigError, match="--blocks must be an integer"):
            check_blocks(bad)


TINY = ReproduceSize(calibration_targets=60, interface_targets=6, trials=2, n_boot=20)


def test_reproduce_blocks_runs_held_out_seeds_and_reports_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(rp, "QUICK", TINY)
    out = tmp_path / "r"
    argv = ["reproduce", "--quick", "--preset", "quick", "--executor", "serial", "--no-progress"]
    assert main([*argv, "--out", str(out), "--blocks", "2", "--seed", "5"]) == 0
    assert "wrote" in capsys.readouterr().out
    for b in (1, 2):
        cfg = json.loads((out / f"blocks/block{b}/config.json").read_text())
        assert cfg["seed"] == 5 + 2 * b and cfg["trials"] == 2
        trials = pd.read_csv(out / f"blocks/block{b}/trials.csv")
        assert set(trials["seed"]) == {5 + 2 * b, 6 + 2 * b}
    main_cfg = json.loads((out / "search/config.json").read_text())
    assert main_cfg["calibration"] == cfg["calibration"]  # one calibration for every block
    frame = pd.read_csv(out / "fidelity.csv")
    assert list(dict.fromkeys(frame["block"])) == ["0", "1", "2", POOLED]
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## Held-out seed blocks" in report and "| 0 (the run's own seeds) | 5–6 |" in report
    folders = [out / "search", out / "blocks/block1", out / "blocks/block2"]
    requests = sum(int(pd.read_csv(f / "summary.csv")["total_vlm_requests"].sum()) for f in folders)
    assert f"**search-study VLM usage (and the held-out blocks)**: {requests} requests" in report
    assert "**held-out seed blocks**: 2 of 2 seeds (seeds 7–10)" in report


def test_reproduce_refuses_bad_blocks_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r"
    assert main(["reproduce", "--quick", "--out", str(out), "--blocks", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--blocks must be an integer in [0, 20]" in err[0]
    assert not out.exists()
    seed_max = 2**63 - 1  # SEED_MAX: the seeds of every block must fit
    assert main(["reproduce", "--quick", "--out", str(out), "--seed", str(seed_max - 10),
                 "--blocks", "2"]) == 2  # fmt: skip
    assert "exceeds the largest seed" in capsys.readouterr().err and not out.exists()
