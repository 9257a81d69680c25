"""A serial port read in a thread, reopened when it vanishes.

The force bridge's transport. The reader thread opens the port (pyserial by
default: a USB serial adapter, an Uno's /dev/ttyACM0 or the stand-in's
pseudo-terminal all go the same way), reads whatever has arrived, stamps it
with the receive time and hands it to ``on_data`` at once: a reader that
waited to gather more per call would lose what came during the wait if the
device went before it ended (a hung-up port discards its input). When the port cannot be
opened or a read fails (the cable was pulled, the device node vanished), it
closes the port, says so once through ``on_state`` and tries again every
``retry_period_s`` until it opens again.

With ``rt_priority`` the reader thread runs at that SCHED_FIFO priority, so
it empties the port's kernel buffer (about 1.5 s of the force stream on a
pseudo-terminal, several seconds on a USB serial port) however busy the
machine is.

No ROS here: the node gives a clock and the callbacks.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import os
import threading
import time
from collections.abc import Callable
from typing import Protocol

from legdrop_daq.nodes.priority import name_this_thread


class SerialPort(Protocol):
    """What the link needs of an open port (a ``serial.Serial`` has it)."""

    def read(self, size: int = 1) -> bytes: ...

    @property
    def in_waiting(self) -> int: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


class LinkState(enum.Enum):
    WAITING = "not open yet"  # never opened since start
    OPEN = "open"
    LOST = "lost"  # was open, vanished; retrying
    STOPPED = "stopped"


def pyserial_opener(port: str, baud: int, read_timeout_s: float = 0.05) -> Callable[[], SerialPort]:
    """A function that opens ``port`` at ``baud`` 8N1 with pyserial."""

    def open_port() -> SerialPort:
        import serial

        return serial.Serial(port, baud, timeout=read_timeout_s)

    return open_port


class SerialLink:
    """Reads a serial port in a thread and reopens it after it vanishes.

    - ``on_data(chunks)``: the bytes of one wake, as (data, receive_s)
      chunks in order, each with ``clock()`` taken right after its read
      returned: what had arrived when the reader woke;
    - ``on_state(state, message)``: the link opened, was lost, or could not
      be opened (once per outage, not at every retry);
    - ``on_closed(receive_s)``: the port closed (before ``on_state`` says
      LOST, and at stop), so the consumer can finish what it holds.

    Callbacks run in the reader thread.
    """

    def __init__(
        self,
        opener: Callable[[], SerialPort],
        *,
        on_data: Callable[[list[tuple[bytes, float]]], None],
        on_state: Callable[[LinkState, str], None],
        on_closed: Callable[[float], None] = lambda receive_s: None,
        clock: Callable[[], float] = time.time,
        retry_period_s: float = 1.0,
        name: str = "serial",
        rt_priority: int = 0,
    ) -> None:
        self._opener = opener
        self._on_data = on_data
        self._on_state = on_state
        self._on_closed = on_closed
        self._clock = clock
        self.retry_period_s = retry_period_s
        self.name = name
        if not 0 <= rt_priority <= 99:
            raise ValueError(f"rt_priority must be 0 (off) or 1..99, got {rt_priority}")
        self.rt_priority = rt_priority
        #: why the reader runs at normal priority although asked otherwise, or ""
        self.priority_warning = ""
        self.state = LinkState.WAITING
        self.opens = 0
        self.failures = 0
        self.bytes_read = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def _run(self) -> None:
        name_this_thread("serial-reader")
        if self.rt_priority:
            # This thread only (Linux schedules threads): the reader then wakes
            # as bytes come however busy the machine is; it does little else.
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except OSError as exc:
                self.priority_warning = (
                    f"no real-time priority {self.rt_priority} for the reader of {self.name}"
                    f" ({exc.strerror}): it reads at normal priority"
                )
        reported = False
        while not self._stop.is_set():
            try:
                port = self._opener()
            except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
                self.failures += 1
                if not reported:
                    self._on_state(self.state, f"cannot open {self.name}: {_reason(exc)}")
                    reported = True
                self._stop.wait(self.retry_period_s)
                continue
            reported = False
            self.opens += 1
            self.state = LinkState.OPEN
            self._on_state(LinkState.OPEN, f"opened {self.name}")
            error = self._read(port)
            with contextlib.suppress(OSError):
                port.close()
            self._on_closed(self._clock())
            if error is None:
                break
            self.state = LinkState.LOST
            self._on_state(LinkState.LOST, f"lost {self.name}: {error}")
            reported = True
            self._stop.wait(self.retry_period_s)
        self.state = LinkState.STOPPED

    def _read(self, port: SerialPort) -> str | None:
        """Read until stopped (None) or the port fails (the reason). What was
        read before a failure (the device's last frames before it went) is
        handed on first."""
        chunks: list[tuple[bytes, float]] = []
        try:
            port.reset_input_buffer()  # bytes from before we listened
            while not self._stop.is_set():
                data = port.read(1)  # returns after the read timeout if nothing came
                if not data:
                    continue
                chunks = [(data, self._clock())]
                waiting = port.in_waiting
                if waiting:
                    chunks = [(data + port.read(waiting), self._clock())]
                self._deliver(chunks)
                chunks = []
        except (OSError, ValueError) as exc:
            self._deliver(chunks)
            return _reason(exc)
        return None

    def _deliver(self, chunks: list[tuple[bytes, float]]) -> None:
        if chunks:
            self.bytes_read += sum(len(chunk) for chunk, _ in chunks)
            self._on_data(chunks)


_HINTS = {
    errno.ENOENT: "no such port (is the Arduino plugged in, and is this its port?)",
    errno.EACCES: "permission denied (add the user to the dialout group)",
    errno.EBUSY: "the port is busy (another program has it open)",
}


def _reason(exc: BaseException) -> str:
    """One line for why an open or a read failed."""
    code = getattr(exc, "errno", None)
    if code in _HINTS:
        return _HINTS[code]
    if isinstance(code, int) and code > 0:
        return os.strerror(code)
    return str(exc) or type(exc).__name__
