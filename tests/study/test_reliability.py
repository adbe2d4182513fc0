"""Study folders and processes under stress: the folder lock, orphaned pool workers after
``kill -9``, the worker cap, an unreachable Ray cluster, file modes, plotting state.

Every wait is bounded; the only network is 127.0.0.1.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from vlmsearch.cli import main
from vlmsearch.errors import VlmsearchError
from vlmsearch.study import executors
from vlmsearch.study.executors import LocalExecutor, probe_ray_address
from vlmsearch.study.store import LOCK_NAME, StudyError, study_lock
from vlmsearch.util import atomic_write_text

ROOT = Path(__file__).resolve().parents[2]
SEARCH = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random"]
SEARCH += ["--executor", "serial", "--no-progress"]


def _wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _python(script: str, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


@pytest.fixture
def lock_holder(tmp_path: Path) -> Iterator[tuple[Path, subprocess.Popen[str]]]:
    """Another process holding the lock of tmp_path/"study" (as a running study does)."""
    out = tmp_path / "study"
    proc = _python(
        """
        import sys, time
        from vlmsearch.study.store import study_lock
        with study_lock(sys.argv[1]):
            print("locked", flush=True)
            time.sleep(60)
        """,
        str(out),
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "locked", proc.stderr.read() if proc.stderr else ""
        yield out, proc
    finally:
        proc.kill()
        proc.wait(10)


# -- the lock -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        SEARCH,
        [
            "sweep",
            "--grid",
            "sensor.p_detect=0.5,0.9",
            "--preset",
            "quick",
            "--trials",
            "1",
            "--conditions",
            "random",
            "--no-calibrate",
            "--executor",
            "serial",
            "--no-progress",
        ],
    ],
    ids=["search-study", "sweep"],
)
def test_a_second_run_into_a_locked_folder_stops_at_once(
    argv: list[str],
    lock_holder: tuple[Path, subprocess.Popen[str]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    out, proc = lock_holder
    before = sorted(p.name for p in out.iterdir())
    t0 = time.monotonic()
    assert main([*argv, "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 10
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "another vlmsearch run is using" in lines[0], lines
    assert sorted(p.name for p in out.iterdir()) == before == [LOCK_NAME]  # no trial ran
    proc.send_signal(signal.SIGKILL)  # the kernel drops a dead process's lock
    proc.wait(10)
    assert main([*argv, "--out", str(out)]) == 0
    assert (out / "trials.jsonl").exists()


def test_two_identical_studies_at_once_run_each_trial_once(tmp_path: Path) -> None:
    """Two real processes into one folder: one runs the trials, the other exits 2 (or, if
    it came second, finds them all done)."""
    out = tmp_path / "s"
    script = """
        import sys
        from vlmsearch.cli import main
        sys.exit(main(sys.argv[1:]))
    """
    argv = [*SEARCH[:4], "3", *SEARCH[5:], "--out", str(out)]  # 3 trials
    procs = [_python(script, *argv) for _ in range(2)]
    codes = [p.wait(120) for p in procs]
    assert sorted(codes) in ([0, 0], [0, 2]), [p.stderr.read() for p in procs if p.stderr]
    lines = (out / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 3  # not 6: no trial ran twice


def test_study_lock_is_exclusive_and_reusable(tmp_path: Path) -> None:
    with study_lock(tmp_path / "a"):
        pass
    with study_lock(tmp_path / "a"):  # released on exit
        pass
    with study_lock(tmp_path / "b"), study_lock(tmp_path / "c"):  # other folders: fine
        pass


def test_interface_study_refuses_a_locked_folder(
    lock_holder: tuple[Path, subprocess.Popen[str]],
) -> None:
    from vlmsearch.study.interface_study import run_interface_study
    from vlmsearch.study.targets import make_target_set
    from vlmsearch.vlm import EmbeddedVLM

    out, _ = lock_holder
    with pytest.raises(StudyError, match="another vlmsearch run"):
        run_interface_study(EmbeddedVLM(), ["direct-score"], make_target_set(2), out=out,
                            progress=False, n_boot=10)  # fmt: skip


# -- pool workers die with their parent -------------------------------------------------------

_ORPHAN_SCRIPT = """
    import os, sys, time
    from pathlib import Path
    from vlmsearch.study.executors import LocalExecutor

    def task(i):
        Path(sys.argv[1], f"{os.getpid()}.pid").write_text(str(i))
        time.sleep(120)
        return i

    if __name__ == "__main__":
        for _ in LocalExecutor(2).run(task, [0, 1, 2, 3]):
            pass
"""


def _gone(pid: int) -> bool:
    """Dead or a zombie (killed, waiting only for its new parent to reap it)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="kill -9 is POSIX")
def test_pool_workers_exit_when_the_parent_is_killed(tmp_path: Path) -> None:
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(_ORPHAN_SCRIPT))
    pids = tmp_path / "pids"
    pids.mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    parent = subprocess.Popen([sys.executable, str(script), str(pids)], env=env)
    workers: list[int] = []
    try:
        _wait_for(lambda: len(list(pids.iterdir())) >= 2, 60, "two workers to start")
        workers = [int(p.stem) for p in pids.iterdir()]
        assert parent.pid not in workers and not any(_gone(w) for w in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        _wait_for(lambda: all(_gone(w) for w in workers), 10, "the orphaned workers to exit")
    finally:
        for pid in workers:  # never leave a sleeper behind, whatever happened
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()


def test_the_watchdog_alone_ends_an_orphan(tmp_path: Path) -> None:
    """Without the kernel's parent-death signal (other platforms), the watchdog thread."""
    mid = _python(
        """
        import os, time
        from vlmsearch.study import executors
        executors.sys.platform = "not-linux"  # skip prctl: only the watchdog is left
        executors.WATCHDOG_INTERVAL_S = 0.05
        parent = os.getpid()
        child = os.fork()
        if child == 0:
            executors.die_with_parent(parent)
            time.sleep(60)
            os._exit(0)
        print(child, flush=True)
        time.sleep(60)
        """
    )
    assert mid.stdout is not None
    child = int(mid.stdout.readline())
    try:
        assert not _gone(child)
        mid.send_signal(signal.SIGKILL)
        mid.wait(10)
        _wait_for(lambda: _gone(child), 10, "the watchdog to end the orphan")
    finally:
        if not _gone(child):
            os.kill(child, signal.SIGKILL)


# -- workers, Ray -------------------------------------------------------------------------------


def test_local_pool_never_starts_more_processes_than_tasks(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sizes: list[int] = []
    real = executors.ProcessPoolExecutor

    def recording(max_workers: int, **kw: Any) -> Any:
        sizes.append(max_workers)
        return real(max_workers=max_workers, **kw)

    monkeypatch.setattr(executors, "ProcessPoolExecutor", recording)
    got = sorted(r for _, r in LocalExecutor(64).run(abs, [-1, -2, -3]))
    assert got == [1, 2, 3] and sizes == [3]
    assert [r for _, r in LocalExecutor(64).run(abs, [-4])] == [4] and sizes == [3]  # serial


def test_unreachable_ray_address_fails_fast() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(VlmsearchError, match="cannot reach the Ray cluster"):
            probe_ray_address(address, timeout=2.0)
    assert time.monotonic() - t0 < 5
    with pytest.raises(VlmsearchError, match="host:port"):
        probe_ray_address("127.0.0.1")
    probe_ray_address(None)
    probe_ray_address("auto")  # left to ray, which answers quickly


def test_ray_address_that_never_answers_times_out(monkeypatch: pytest.MonkeyPatch) -> None:
    def blackhole(address: tuple[str, int], timeout: float) -> socket.socket:
        raise TimeoutError("timed out")  # what a dropped SYN looks like after `timeout`

    monkeypatch.setattr(executors.socket, "create_connection", blackhole)
    with pytest.raises(VlmsearchError, match=r"no answer within 0\.5 s"):
        probe_ray_address("10.255.255.1:6379", timeout=0.5)


def test_listening_ray_address_passes_the_probe() -> None:
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        probe_ray_address(f"127.0.0.1:{srv.getsockname()[1]}", timeout=2.0)


def test_search_study_with_an_unreachable_ray_cluster_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("ray")
    t0 = time.monotonic()
    argv = [*SEARCH[:-3], "--executor", "ray", "--address", "127.0.0.1:1", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "s")]) == 2
    assert time.monotonic() - t0 < 15
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Ray cluster at 127.0.0.1:1" in lines[0]
    assert not (tmp_path / "s").exists()


# -- files ----------------------------------------------------------------------------------


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_results_are_created_as_the_umask_says(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "r.csv", "a,b\n")
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    finally:
        os.umask(old)
    mode = (tmp_path / "r.csv").stat().st_mode & 0o777
    assert mode == 0o666 & ~umask == plain.stat().st_mode & 0o777


def test_study_plot_leaves_the_matplotlib_backend_alone(tmp_path: Path) -> None:
    import matplotlib

    from vlmsearch.config import get_preset
    from vlmsearch.study.conditions import parse_conditions
    from vlmsearch.study.search_study import run_search_study

    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        res = run_search_study(get_preset("quick"), parse_conditions("random"), tmp_path,
                               trials=1, executor="serial", progress=False)  # fmt: skip
        assert (tmp_path / "outcomes.png").exists() and len(res.trials) == 1
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(before)
