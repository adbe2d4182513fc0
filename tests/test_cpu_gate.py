"""`util.CpuGate`: one holder at a time, released only by its holder, for network waits."""

from __future__ import annotations

import threading

from vlmsearch.util import CpuGate


def test_released_is_a_no_op_for_a_thread_that_does_not_hold_it() -> None:
    gate = CpuGate()
    with gate.released():  # not held: nothing to release, no error
        pass
    with gate.held():
        with gate.released(), gate.released():  # the inner one has nothing to release
            pass
        # held again after the wait
        assert not gate._lock.acquire(blocking=False)


def test_waits_overlap_and_work_takes_turns() -> None:
    """Two holders: the work sections never overlap, the waits do."""
    gate = CpuGate()
    inside = []
    overlap = []
    waiting = threading.Barrier(2, timeout=5)

    def episode() -> None:
        with gate.held():
            inside.append(1)
            overlap.append(len(inside))
            inside.pop()
            with gate.released():
                waiting.wait()  # both threads must be waiting at once to pass
            inside.append(1)
            overlap.append(len(inside))
            inside.pop()

    threads = [threading.Thread(target=episode) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert not any(t.is_alive() for t in threads)
    assert overlap == [1, 1, 1, 1]


def test_an_error_inside_leaves_the_gate_usable() -> None:
    gate = CpuGate()
    try:
        with gate.held(), gate.released():
            raise ValueError("boom")
    except ValueError:
        pass
    done = threading.Event()

    def other() -> None:
        with gate.held():
            done.set()

    t = threading.Thread(target=other)
    t.start()
    t.join(timeout=5)
    assert done.is_set()
