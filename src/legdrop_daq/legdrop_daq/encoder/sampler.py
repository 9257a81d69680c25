"""The 8 kHz sampling loop, in a process of its own, and its shared ring buffer.

The loop reads the encoder on absolute deadlines ``t0 + k T`` of
CLOCK_MONOTONIC (so no drift accumulates), far from the ROS executor and the
node's GIL: :class:`Sampler` starts it with multiprocessing's "spawn" (a
fresh interpreter, never a fork of a process with DDS threads), and the node
drains what it wrote from a ``multiprocessing.shared_memory`` ring.

Per deadline k the loop sleeps (clock_nanosleep, TIMER_ABSTIME, timer slack
1 ns) until ``spin_s`` before it, spins the rest, reads the chip and stores
one slot: index k, read time (CLOCK_MONOTONIC just before the transfer, in
ns), the raw frame, and LATE when the read started more than half a period
after its deadline or itself took longer than that (the process was
preempted during the read, so its time is uncertain). A loop that fell
behind reads the missed deadlines at once, each late-flagged with its own
read time, so nothing is lost; only when it is more than ``max_catch_up_s``
behind does it skip to the present, and the skipped indices are a visible
gap. The ring holds ``ring_s`` of samples; if the node does not drain it for
longer, the oldest are overwritten and the node sees the gap.

The sampler publishes the ring's head under a lock that it only ever tries
(never waits for), which gives the memory ordering a weakly ordered CPU
(the Pi's ARM) needs without letting the node block the loop.

Optional: SCHED_FIFO priority, CPU affinity and locked memory, each a
warning (sent back to the node) when not permitted.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import importlib.machinery
import math
import multiprocessing as mp
import os
import signal
import struct
import sys
import time
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from legdrop_daq.contract import EncoderFlag
from legdrop_daq.encoder import as5311
from legdrop_daq.encoder.backends import BackendConfig, EncoderHardwareError, open_backend

__all__ = [
    "SLOT_DTYPE",
    "Sampler",
    "SamplerConfig",
    "SamplerInfo",
    "absolute_sleeper",
    "apply_realtime",
]

#: One sample in the ring.
SLOT_DTYPE = np.dtype([("index", "<u8"), ("t_ns", "<i8"), ("frame", "<u4"), ("flags", "<u4")])
_SLOT = struct.Struct("<QqII")
assert _SLOT.size == SLOT_DTYPE.itemsize
# Header, written by the sampler: head (samples written), magnitude sequence,
# magnitude read time, magnitude frame, samples skipped, magnitude reads that
# found no slack. Byte _STOP is the node's stop request (only the node writes it).
_HEADER = struct.Struct("<QQqQQQ")
_STOP = 56
_HEADER_SIZE = 64
_LATE = int(EncoderFlag.LATE)


@dataclass(frozen=True)
class SamplerConfig:
    backend: BackendConfig = field(default_factory=BackendConfig)
    rate_hz: float = 8000.0
    spin_s: float = 40e-6
    max_catch_up_s: float = 1.0
    magnitude_period_s: float = 1.0
    rt_priority: int = 0  # SCHED_FIFO priority; 0 = normal scheduling
    cpu: int = -1  # pin to this CPU; -1 = any
    ring_s: float = 8.0
    start_timeout_s: float = 20.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 50_000):
            raise ValueError(f"rate_hz must be in (0, 50000], got {self.rate_hz}")
        if self.rt_priority < 0 or self.rt_priority > 99:
            raise ValueError(f"rt_priority must be 0..99, got {self.rt_priority}")

    @property
    def ring_slots(self) -> int:
        return max(1024, int(self.ring_s * self.rate_hz))


@dataclass(frozen=True)
class SamplerInfo:
    """What the sampler says once it runs."""

    t0_ns: int
    period_ns: float
    device: str
    position_format: as5311.FrameFormat
    magnitude_format: as5311.FrameFormat
    warnings: tuple[str, ...]
    pid: int


# --------------------------------------------------------------------------
# libc: clock_nanosleep(TIMER_ABSTIME), prctl(PR_SET_TIMERSLACK), mlockall


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _libc() -> Any:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def absolute_sleeper() -> Any:
    """sleep_until(t_ns) on CLOCK_MONOTONIC with an absolute deadline."""
    libc = _libc()
    nanosleep = libc.clock_nanosleep
    nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    ts = _Timespec()
    ref = ctypes.byref(ts)

    def sleep_until(t_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
        nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ref, None)

    return sleep_until


def apply_realtime(config: SamplerConfig) -> list[str]:
    """This process's timer slack, CPU, priority and memory lock as ``config`` asks.

    Returns a warning for each that is not permitted (the process goes on
    without it). The benchmarks' bare loops use it too, to run as the sampler.
    """
    warnings: list[str] = []
    libc = _libc()
    with contextlib.suppress(Exception):
        libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    if config.cpu >= 0:
        try:
            os.sched_setaffinity(0, {config.cpu})
        except (OSError, ValueError) as exc:
            warnings.append(f"cannot pin the sampler to CPU {config.cpu} ({exc}); it runs on any")
    if config.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(config.rt_priority))
        except OSError as exc:
            warnings.append(
                f"no real-time priority {config.rt_priority} for the sampler ({exc.strerror});"
                " it samples at normal priority: give the user an rtprio limit"
                " (/etc/security/limits.d) or run with CAP_SYS_NICE"
            )
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            warnings.append(
                f"cannot lock the sampler's memory ({os.strerror(ctypes.get_errno())});"
                " page faults may delay samples: raise the memlock limit"
            )
    return warnings


# --------------------------------------------------------------------------
# The sampler process


def _attach(name: str) -> shared_memory.SharedMemory:
    # A spawned child shares the parent's resource tracker, so attaching adds
    # nothing the parent's unlink does not remove.
    return shared_memory.SharedMemory(name=name)


def _sampler_main(config: SamplerConfig, shm_name: str, lock: Any, conn: Any) -> None:
    """Entry point of the sampler process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the node, which stops us
    shm = _attach(shm_name)
    try:
        try:
            backend = open_backend(config.backend)
        except (EncoderHardwareError, ValueError) as exc:
            conn.send(("error", str(exc)))
            return
        try:
            _run(config, backend, shm, lock, conn)
        finally:
            backend.close()
    finally:
        shm.close()
        conn.close()


def _run(config: SamplerConfig, backend: Any, shm: Any, lock: Any, conn: Any) -> None:
    """The sampler process: real-time set-up, the deadline loop with its reads and ring
    writes, and the stop. One function past 80 lines because the loop's state lives
    in locals: at 8 kHz an attribute lookup per read costs."""
    warnings = apply_realtime(config)
    buf = shm.buf
    slots = config.ring_slots
    pack_slot = _SLOT.pack_into
    mono = time.monotonic_ns
    read = backend.read
    sleep_until = absolute_sleeper()
    parent = os.getppid()

    backend.read()  # the first read after opening may find the clock at the wrong level
    t = mono()
    mag_frame = int.from_bytes(backend.read(magnitude=True), "big")
    mag_cost_ns = mono() - t
    backend.read()
    mag_seq, mag_t, mag_skipped = 1, t, 0

    period = 1e9 / config.rate_hz
    late_ns = period / 2
    spin_ns = int(config.spin_s * 1e9)
    behind_limit_ns = max(config.max_catch_up_s * 1e9, period)
    mag_every_ns = int(config.magnitude_period_s * 1e9) if config.magnitude_period_s > 0 else 0
    next_mag = t + mag_every_ns
    gc.collect()
    gc.freeze()
    gc.disable()
    t0 = mono() + 2_000_000
    conn.send(("ready", SamplerInfo(
        t0_ns=t0, period_ns=period, device=backend.device,
        position_format=backend.frame_format(), magnitude_format=backend.frame_format(True),
        warnings=tuple(warnings), pid=os.getpid(),
    )))  # fmt: skip
    k = 0
    skipped = 0
    head = 0
    error = ""
    while True:
        deadline = t0 + int(k * period)
        now = mono()
        if now < deadline:
            if now < deadline - spin_ns:
                sleep_until(deadline - spin_ns)
            while mono() < deadline:
                pass
        elif now - deadline > behind_limit_ns:
            k_now = int((now - t0) // period)
            skipped += k_now - k
            k = k_now
            deadline = t0 + int(k * period)
        t = mono()
        try:
            frame = int.from_bytes(read(), "big")
        except OSError as exc:
            error = f"{backend.device}: read failed after {k} samples: {exc}"
            break
        # Late: started more than half a period after the deadline, or took
        # that long (preempted during the read: its time is uncertain).
        flags = _LATE if t - deadline > late_ns or mono() - t > late_ns else 0
        pack_slot(buf, _HEADER_SIZE + (k % slots) * 24, k, t, frame, flags)
        k += 1
        head = k
        if lock.acquire(False):
            try:
                _HEADER.pack_into(buf, 0, head, mag_seq, mag_t, mag_frame, skipped, mag_skipped)
            finally:
                lock.release()
        if mag_every_ns and t >= next_mag:
            slack = t0 + int(k * period) - mono()
            if slack > 2 * mag_cost_ns + spin_ns:
                t_mag = mono()
                mag_frame = int.from_bytes(read(magnitude=True), "big")
                mag_cost_ns = max(mag_cost_ns // 2, mono() - t_mag)
                read()  # back to position reads: prime the clock's idle level
                mag_seq += 1
                mag_t = t_mag
                next_mag = t_mag + mag_every_ns
            elif t - next_mag > mag_every_ns:
                mag_skipped += 1
                next_mag = t
        if buf[_STOP]:
            break
        if not k & 0x1FFF and os.getppid() != parent:
            break  # the node died
    gc.enable()
    with lock:
        _HEADER.pack_into(buf, 0, head, mag_seq, mag_t, mag_frame, skipped, mag_skipped)
    conn.send(("stopped", {"samples": head, "skipped": skipped, "error": error}))


# --------------------------------------------------------------------------
# The node's side


@contextlib.contextmanager
def _main_not_reimported() -> Any:
    """Start a spawned process without it re-running the parent's main script.

    "spawn" runs the parent's __main__ file again in the child (to find
    functions defined there) unless the main module is named by a module
    spec. The sampler needs nothing from it, and a main script (the node's
    entry point, a benchmark, a user's script) may import rclpy or even start
    another sampler at import. Naming the main module "__main__" for the
    duration of start() makes the child skip it.
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None:
        yield
        return
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        main.__spec__ = None


class Sampler:
    """Starts the sampler process and drains its ring (the node's side).

    Raises :class:`EncoderHardwareError` when the backend cannot be opened
    (the message is the backend's) or the process does not start.
    """

    def __init__(self, config: SamplerConfig) -> None:
        self.config = config
        ctx = mp.get_context("spawn")
        self._slots = config.ring_slots
        self._shm = shared_memory.SharedMemory(
            create=True, size=_HEADER_SIZE + self._slots * SLOT_DTYPE.itemsize
        )
        self._shm.buf[:_HEADER_SIZE] = bytes(_HEADER_SIZE)
        self._ring = np.ndarray(
            (self._slots,), dtype=SLOT_DTYPE, buffer=self._shm.buf, offset=_HEADER_SIZE
        )
        self._lock = ctx.Lock()
        self._conn, child_conn = ctx.Pipe()
        self._process = ctx.Process(
            target=_sampler_main,
            args=(config, self._shm.name, self._lock, child_conn),
            name="legdrop-encoder-sampler",
            daemon=True,
        )
        self.tail = 0
        self.lost = 0
        self.result: dict[str, Any] | None = None
        with _main_not_reimported():
            self._process.start()
        child_conn.close()
        try:
            self.info = self._await_ready(config.start_timeout_s)
        except BaseException:
            self._kill()
            self._release()
            raise

    def _await_ready(self, timeout_s: float) -> SamplerInfo:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._conn.poll(0.05):
                try:
                    kind, payload = self._conn.recv()
                except EOFError:
                    break
                if kind == "error":
                    raise EncoderHardwareError(payload)
                return payload
            if not self._process.is_alive():
                break
        raise EncoderHardwareError(
            f"the encoder sampler process did not start within {timeout_s:g} s"
            f" (exit code {self._process.exitcode})"
        )

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def alive(self) -> bool:
        return self._process.is_alive()

    def header(self) -> tuple[int, ...]:
        with self._lock:
            return _HEADER.unpack_from(self._shm.buf, 0)

    def drain(self) -> np.ndarray:
        """The slots written since the last drain (a copy, in index order)."""
        head = self.header()[0]
        tail = self.tail
        if head - tail > self._slots:
            tail = head - self._slots  # overwritten before we came: a gap in the index
        n = head - tail
        if n <= 0:
            return np.empty(0, dtype=SLOT_DTYPE)
        expected = np.arange(tail, head, dtype=np.uint64)
        out = self._ring[expected % np.uint64(self._slots)].copy()
        # Slots the sampler overwrote while we copied are lost (a gap).
        now_head = self.header()[0]
        keep = out["index"] == expected
        if now_head - self._slots > tail:
            keep &= expected >= np.uint64(now_head - self._slots + 1)
        if not keep.all():
            out = out[keep]
        self.lost += (head - self.tail) - len(out)
        self.tail = head
        return out

    def magnitude(self) -> tuple[int, int, int, int]:
        """(sequence number, read time ns, frame, reads skipped for want of slack)."""
        h = self.header()
        return h[1], h[2], h[3], h[5]

    def skipped(self) -> int:
        return self.header()[4]

    def messages(self) -> list[tuple[str, Any]]:
        out = []
        while self._conn.poll(0):
            try:
                out.append(self._conn.recv())
            except EOFError:
                break
        for kind, payload in out:
            if kind == "stopped":
                self.result = payload
        return out

    def cpu_seconds(self) -> float:
        """CPU time (user + system) the sampler process used so far."""
        try:
            with open(f"/proc/{self._process.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return math.nan

    def stop(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Ask the loop to stop and wait for it; the final ring stays drainable."""
        if self._process.is_alive():
            self._shm.buf[_STOP] = 1
            deadline = time.monotonic() + timeout_s
            while self.result is None and time.monotonic() < deadline:
                if self._conn.poll(0.05):
                    self.messages()
                elif not self._process.is_alive():
                    self.messages()
                    break
            self._process.join(max(0.1, deadline - time.monotonic()))
        self._kill()
        return self.result or {"error": "the sampler process ended without a report"}

    def _kill(self) -> None:
        if self._process.is_alive():
            self._process.kill()
        self._process.join(5.0)

    def _release(self) -> None:
        self._ring = None  # type: ignore[assignment]
        with contextlib.suppress(Exception):
            self._conn.close()
        with contextlib.suppress(Exception):
            self._shm.close()
        with contextlib.suppress(Exception):
            self._shm.unlink()

    def close(self) -> None:
        """Stop (if running) and free the ring."""
        self.stop()
        self._release()
