"""nodes.periodic: a node's 10 ms work in a thread of its own."""

from __future__ import annotations

import threading
import time

import pytest

from legdrop_daq.nodes.periodic import Periodic


def wait_for(condition, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return condition()


def test_it_calls_the_work_until_stopped_and_not_after():
    calls = []
    periodic = Periodic(0.005, lambda: calls.append(time.monotonic()), on_error=pytest.fail)
    periodic.start()
    assert wait_for(lambda: len(calls) >= 5)
    periodic.stop()
    stopped = len(calls)
    time.sleep(0.05)
    assert len(calls) == stopped
    assert periodic.calls == stopped


def test_stop_returns_after_a_call_that_outlasts_its_wait():
    # the node closes what the work uses once stop returns (the sampler's
    # ring): a call held up past the join's timeout must be over by then
    running = threading.Event()
    log = []

    def work() -> None:
        log.append("start")
        running.set()
        time.sleep(0.3)
        log.append("end")

    periodic = Periodic(0.005, work, on_error=pytest.fail)
    periodic.start()
    assert running.wait(5.0)
    periodic.stop(timeout_s=0.01)
    log.append("stopped")
    time.sleep(0.05)
    assert log == ["start", "end", "stopped"]


def test_the_work_runs_under_the_lock_the_node_gives():
    lock = threading.Lock()
    held = []
    periodic = Periodic(0.005, lambda: held.append(lock.locked()), on_error=pytest.fail, lock=lock)
    with lock:  # the node's other callbacks hold it: no call meanwhile
        periodic.start()
        time.sleep(0.05)
        assert held == []
    assert wait_for(lambda: len(held) >= 2)
    periodic.stop()
    assert all(held)


def test_an_exception_stops_the_calls_and_goes_to_on_error():
    errors: list[BaseException] = []
    calls = []

    def work() -> None:
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("publisher gone")

    periodic = Periodic(0.005, work, on_error=errors.append)
    periodic.start()
    assert wait_for(lambda: errors)
    time.sleep(0.05)
    assert len(calls) == 3
    assert [str(e) for e in errors] == ["publisher gone"]
    periodic.stop()


def test_a_period_must_be_positive():
    with pytest.raises(ValueError, match="period"):
        Periodic(0.0, lambda: None, on_error=pytest.fail)
