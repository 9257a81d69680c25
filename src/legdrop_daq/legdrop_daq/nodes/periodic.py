"""A node's frequent work in a thread of its own, off rclpy's executor.

A sensor node publishes a batch every 10 ms. On an rclpy timer each call
goes through the Python SingleThreadedExecutor's wait set, which costs more
CPU than the batch itself; rclpy's EventsExecutor is cheaper but lets
timers slip by up to 0.1 s on a loaded machine. :class:`Periodic` calls the
work from a plain thread on a grid of the period instead (a late call is
not caught up: the next one comes on the grid), and the node keeps its
executor for what is rare (diagnostics, services, parameters).

The work runs concurrently with the executor's callbacks: the node guards
what both touch with ``lock``, which :class:`Periodic` holds during each
call. An exception in the work stops the calls and goes to ``on_error``
(the node logs it and finishes), never silently.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager

from legdrop_daq.nodes.priority import name_this_thread


class Periodic:
    """Calls ``work()`` every ``period_s`` in a daemon thread until :meth:`stop`."""

    def __init__(
        self,
        period_s: float,
        work: Callable[[], None],
        *,
        on_error: Callable[[BaseException], None],
        lock: AbstractContextManager | None = None,
        name: str = "periodic",
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s}")
        self.period_s = float(period_s)
        self._work = work
        self._on_error = on_error
        # every call holds it, so stop() can wait out one that is running
        self._lock = lock if lock is not None else threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.calls = 0

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """No call runs once this returns, so the node may close what the work
        uses. A call that outlasts ``timeout_s`` (a machine that held the
        thread up) is waited for through the lock it holds. Not to be called
        with that lock held (from the work itself it only stops the calls)."""
        self._stop.set()
        if not self._thread.is_alive() or self._thread is threading.current_thread():
            return
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            with self._lock:  # the running call ends; later ones see the stop
                pass

    def _run(self) -> None:
        name_this_thread(self._thread.name)
        due = time.monotonic() + self.period_s
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            try:
                with self._lock:
                    if self._stop.is_set():
                        return
                    self._work()
            except Exception as exc:  # handed on: the node decides
                self._on_error(exc)
                return
            self.calls += 1
            due += self.period_s
            late = time.monotonic() - due
            if late >= 0:  # on the grid: the calls missed are not caught up
                due += math.ceil(late / self.period_s + 1e-9) * self.period_s
