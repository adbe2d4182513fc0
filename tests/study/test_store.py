from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vlmsearch.study.executors import LocalExecutor, SerialExecutor, make_executor
from vlmsearch.study.store import StudyError, TrialLog, check_or_write_config, check_study_kind
from vlmsearch.util import atomic_write_text


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    atomic_write_text(p, "one")
    atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_write_failure_keeps_old(tmp_path: Path) -> None:
    from vlmsearch.util import atomic_write

    p = tmp_path / "a.txt"
    atomic_write_text(p, "old")

    def boom(tmp: Path) -> None:
        tmp.write_text("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(p, boom)
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_trial_log_dedupes_and_reloads(tmp_path: Path) -> None:
    log = TrialLog(tmp_path / "t.jsonl", ("condition", "seed"))
    log.append({"condition": "a", "seed": 1, "x": 1})
    log.append({"condition": "a", "seed": 1, "x": 2})  # duplicate key ignored
    log.append({"condition": "b", "seed": 1, "x": 3})
    again = TrialLog(tmp_path / "t.jsonl", ("condition", "seed"))
    assert len(again) == 2 and ("a", 1) in again
    assert [r["x"] for r in again.records()] == [1, 3]


def test_trial_log_cuts_torn_last_line(tmp_path: Path) -> None:
    p = tmp_path / "t.jsonl"
    p.write_text(json.dumps({"condition": "a", "seed": 0}) + "\n" + '{"condition": "a", "se')
    with pytest.warns(RuntimeWarning, match="incomplete"):
        log = TrialLog(p, ("condition", "seed"))
    assert len(log) == 1
    log.append({"condition": "a", "seed": 1})
    lines = p.read_text().splitlines()
    assert [json.loads(x)["seed"] for x in lines] == [0, 1]


def test_config_mismatch_is_an_error(tmp_path: Path) -> None:
    assert check_or_write_config(tmp_path, {"seed": 3, "v": "x"}, key_fields=["seed"]) is False
    assert check_or_write_config(tmp_path, {"seed": 3, "v": "y"}, key_fields=["seed"]) is True
    with pytest.raises(StudyError, match="different study"):
        check_or_write_config(tmp_path, {"seed": 4}, key_fields=["seed"])


def test_the_trial_count_is_no_part_of_a_study_identity(tmp_path: Path) -> None:
    """More trials extend a folder (config.json then says how many it holds); fewer run
    nothing new and leave the count; the preset's own ``trials`` is not compared either."""
    import json

    def cfg(n: int, preset_n: int = 6, seed: int = 0) -> dict[str, object]:
        return {"trials": n, "seed": seed, "preset": {"trials": preset_n, "search": {"a": 1}}}

    keys = ["trials", "seed", "preset"]
    assert check_or_write_config(tmp_path, cfg(3), key_fields=keys, normalise=None) is False
    assert check_or_write_config(tmp_path, cfg(5, 5), key_fields=keys, normalise=None) is True
    stored = json.loads((tmp_path / "config.json").read_text())
    assert stored["trials"] == stored["preset"]["trials"] == 5
    assert check_or_write_config(tmp_path, cfg(2, 2), key_fields=keys, normalise=None) is True
    assert json.loads((tmp_path / "config.json").read_text()) == stored
    with pytest.raises(StudyError, match="differs in seed"):
        check_or_write_config(tmp_path, cfg(5, seed=1), key_fields=keys, normalise=None)


_WRITER = """
import sys, time
from vlmsearch.study.store import TrialLog
log = TrialLog(sys.argv[1], ("seed",))
for s in range(100000):
    log.append({"seed": s, "payload": "x" * 200})
"""


def test_sigkill_mid_write_then_resume(tmp_path: Path) -> None:
    p = tmp_path / "t.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(p)])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and (not p.exists() or p.stat().st_size < 20_000):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = TrialLog(p, ("seed",))
    n = len(log)
    assert n > 10
    seeds = sorted(r["seed"] for r in log.records())
    assert seeds == list(range(n))  # no gaps, no duplicates
    log.append({"seed": n})
    assert len(TrialLog(p, ("seed",))) == n + 1


def _square(x: int) -> int:
    return x * x


def test_executors_agree() -> None:
    tasks = list(range(12))
    serial = dict(SerialExecutor().run(_square, tasks))
    local = dict(LocalExecutor(2).run(_square, tasks))
    assert serial == local == {i: i * i for i in tasks}
    with pytest.raises(Exception, match="unknown executor"):
        make_executor("slurm")


@pytest.mark.parametrize(
    "line",
    [
        '{"condition": "random", "steps": 3}',  # no "trial"
        "[1, 2, 3]",  # not an object
        '{"condition": ["a"], "trial": 0, "x": 1}',  # an unhashable key
        '{"condition": "random", "trial": ' + "9" * 5000 + "}",  # beyond the digit limit
        "[" * 100_000 + "]" * 100_000,  # nested past the recursion limit
    ],
)
def test_trial_log_refuses_a_line_that_is_not_a_trial(tmp_path: Path, line: str) -> None:
    path = tmp_path / "t.jsonl"
    path.write_text('{"condition": "c", "trial": 1, "x": 1}\n' + line + "\n")
    with pytest.raises(StudyError) as info:
        TrialLog(path, ("condition", "trial"), required=("x",))
    assert ":2 " in str(info.value) and "\n" not in str(info.value)


def test_trial_log_requires_the_study_fields(tmp_path: Path) -> None:
    path = tmp_path / "t.jsonl"
    path.write_text('{"condition": "c", "trial": 1}\n')
    with pytest.raises(StudyError, match="no converged"):
        TrialLog(path, ("condition", "trial"), required=("converged",))


def test_config_of_another_study_kind_is_refused(tmp_path: Path) -> None:
    check_or_write_config(tmp_path, {"study": "search", "a": 1}, key_fields=("study", "a"))
    before = (tmp_path / "config.json").read_bytes()
    with pytest.raises(StudyError, match="holds a search study, not a sweep study"):
        check_or_write_config(tmp_path, {"study": "sweep", "a": 1}, key_fields=("study", "a"))
    with pytest.raises(StudyError, match="holds a search study"):
        check_study_kind(tmp_path, "interface")
    check_study_kind(tmp_path, "search")
    check_study_kind(tmp_path / "empty", "interface")
    assert (tmp_path / "config.json").read_bytes() == before
    (tmp_path / "config.json").write_text("[" * 100_000)
    with pytest.raises(StudyError, match="unreadable"):
        check_study_kind(tmp_path, "search")
