"""A Python stand-in for the Arduino force firmware, on a real pseudo-terminal.

It behaves on the wire like ``firmware/force_daq``: sample frames at 1 kHz
of its own clock and a status frame a second, in the protocol of
:mod:`legdrop_daq.force.protocol`. The bridge node opens its port path (a
symbolic link to the pty's slave side) exactly as it opens /dev/ttyACM0, so
the node's whole serial path runs.

- ``waveform(t)``: the input as a function of device time t in seconds
  (since the device started); ADC counts, or newtons when a
  :class:`~legdrop_daq.force.calibration.ForceCalibration` is given (then the
  counts are ``calibration.to_counts(force)``, with the ADC's quantisation
  and rails).
- ``waveform_clock``: "device" (default) calls ``waveform`` with device time
  as above; "host" calls it with the host clock's time (``clock()``, epoch
  seconds by default) at which the sample is taken, so that a stand-in and
  another emulated device can follow one simulated drop sequence on a
  common time axis whatever the crystal error.
- ``crystal_ppm``: how fast the device's clock runs against the host's
  (+100: its microsecond lasts 100 ppm less than the host's);
  ``micros_start_us``: its micros() when it starts (micros() wraps at 2**32
  as on the Uno; start near the wrap to see it).
- ``reset_on_open`` (default True): as an Uno, the device starts again
  (seq 0, micros() from ``micros_start_us``) each time its port is opened,
  and sends nothing while the port is not open. With False it starts with
  :meth:`start` and keeps running, sending or not, until :meth:`stop`.
  It takes its first sample ``boot_s`` (0.1 s) after a start, as the Uno's
  bootloader waits before the sketch runs.
- A sample's frame is written no sooner than ``wire_latency_us`` of device
  time after its conversion start (default
  :func:`~legdrop_daq.force.protocol.frame_latency_us`: the conversion and
  the frame's 12 bytes at 250000 baud, as the Uno's UART takes them), so
  the bridge's least-latency bound holds as it does on the hardware; then
  bytes are written in bursts every ``burst_s`` (a random interval between
  the two values), as USB serial delivers them.
- ``unplug()`` closes the pty (the bridge's reads fail as when a USB cable
  is pulled) and removes the link; ``replug()`` makes a new pty behind the
  same link.
- ``inject(data)``: raw bytes to send before the next frames (damage);
  ``mute()``: stop sending, the device sampling on.

``truth()`` says what the device did, for tests and benchmarks.

Run it by hand to try the bridge without an Arduino::

    python -m legdrop_daq.force.arduino_standin --link /tmp/ttyFORCE &
    ros2 run legdrop_daq force_bridge_node --ros-args -p port:=/tmp/ttyFORCE \\
        -p newtons_per_volt:=100.0
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

import numpy as np

from legdrop_daq.force.calibration import ADC_MAX_COUNT, ForceCalibration
from legdrop_daq.force.protocol import (
    SAMPLE_PERIOD_US,
    STATUS_PERIOD_US,
    TIME_MODULUS,
    TYPE_SAMPLE,
    TYPE_STATUS,
    encode_frame,
    frame_latency_us,
)

#: Columns of :meth:`ArduinoStandIn.truth`.
TRUTH_COLUMNS = ("boot", "seq", "host_s", "t_us", "counts", "sent")


class StandInError(RuntimeError):
    """The stand-in cannot do what was asked (the message says why)."""


class ArduinoStandIn:
    """The force firmware's behaviour on a pseudo-terminal (see the module docs)."""

    def __init__(
        self,
        waveform: Callable[[float], float],
        *,
        calibration: ForceCalibration | None = None,
        link: str | os.PathLike[str],
        crystal_ppm: float = 0.0,
        micros_start_us: int = 0,
        reset_on_open: bool = True,
        boot_s: float = 0.1,
        burst_s: tuple[float, float] = (0.001, 0.004),
        clock: Callable[[], float] = time.time,
        seed: int = 0,
        waveform_clock: str = "device",
        wire_latency_us: float | None = None,
    ) -> None:
        if waveform_clock not in ("device", "host"):
            raise StandInError(f"waveform_clock must be 'device' or 'host', got {waveform_clock!r}")
        self.waveform_clock = waveform_clock
        if not burst_s[0] > 0 or burst_s[1] < burst_s[0]:
            raise StandInError(f"burst_s must be 0 < low <= high, got {burst_s}")
        self.waveform = waveform
        self.calibration = calibration
        self.link = Path(link)
        self.crystal_ppm = float(crystal_ppm)
        self.micros_start_us = int(micros_start_us)
        self.reset_on_open = reset_on_open
        self.boot_s = float(boot_s)
        self.burst_s = burst_s
        if wire_latency_us is None:
            wire_latency_us = frame_latency_us()
        self.wire_latency_us = float(wire_latency_us)
        if not (math.isfinite(self.wire_latency_us) and self.wire_latency_us >= 0):
            raise StandInError(f"wire_latency_us must be >= 0, got {wire_latency_us!r}")
        self.clock = clock
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._master: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._inject = bytearray()
        self._rows: list[tuple[int, int, float, int, int, int]] = []
        self._running = False  # the device is powered and sampling
        self._listened = False  # somebody had the port open at the last look
        self._muted = False
        self.boots = 0
        self.frames_sent = 0
        self.bytes_dropped = 0  # the pty was full (nobody read)

    # ------------------------------------------------------------------

    @property
    def port(self) -> str:
        """The path the bridge opens."""
        return os.fspath(self.link)

    def start(self) -> ArduinoStandIn:
        if self._thread is not None:
            raise StandInError("the stand-in is already running")
        self._open_pty()
        if not self.reset_on_open:
            self._boot()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="arduino-standin", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            self._close_pty()
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()

    def __enter__(self) -> ArduinoStandIn:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def unplug(self) -> None:
        """As if the USB cable were pulled: the pty closes, the link goes."""
        with self._lock:
            self._close_pty()
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()

    def replug(self) -> None:
        """A new pty behind the same link."""
        with self._lock:
            if self._master is not None:
                raise StandInError("replug() without unplug()")
            self._open_pty()

    def mute(self, muted: bool = True) -> None:
        """Stop (or resume) sending while the device goes on sampling: the
        end of a stream that the bridge can read to its last byte (an unplug
        loses the bytes still in flight)."""
        with self._lock:
            self._muted = muted

    def inject(self, data: bytes) -> None:
        """Send these raw bytes before the next frames."""
        with self._lock:
            self._inject += data

    def truth(self) -> np.ndarray:
        """Per sample the device took: the columns of TRUTH_COLUMNS: which
        start of the device (1, 2, ...), its number since that start (seq
        before wrapping), the host time it was taken (s), its micros()
        (not wrapped), its counts, and whether it was sent (1) or taken
        while nobody listened (0)."""
        with self._lock:
            return np.array(self._rows, dtype=np.float64).reshape(-1, len(TRUTH_COLUMNS))

    # ------------------------------------------------------------------

    def _boot(self) -> None:
        """The device (re)starts: micros() = micros_start_us now, seq from 0."""
        self.boots += 1
        self._running = True
        self._boot_host = self.clock() + self.boot_s  # (the Uno's bootloader waits first)
        self._boot_us = self.micros_start_us
        self._next_k = 1  # the first sample a period after start, like the timer
        self._last_seq_sent: int | None = None
        self._next_status_us = self._boot_us + STATUS_PERIOD_US

    def _device_us(self, host_s: float) -> float:
        return self._boot_us + (host_s - self._boot_host) * 1e6 * (1 + self.crystal_ppm * 1e-6)

    def _host_s(self, device_us: float) -> float:
        return self._boot_host + (device_us - self._boot_us) / (1e6 * (1 + self.crystal_ppm * 1e-6))

    def _counts(self, t_s: float) -> int:
        value = self.waveform(t_s)
        if self.calibration is not None:
            return int(self.calibration.to_counts(value))
        if not math.isfinite(value):
            raise StandInError(f"waveform({t_s}) gave {value!r} counts")
        return min(max(math.floor(value), 0), ADC_MAX_COUNT)

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)  # the bridge opens it; the stand-in sees when (see _listening)
        os.set_blocking(master, False)
        self._master = master
        self._listened = False
        tmp = self.link.with_name(self.link.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(name, tmp)
        os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        if self._master is not None:
            with contextlib.suppress(OSError):
                os.close(self._master)
        self._master = None
        self._listened = False

    def _listening(self) -> bool:
        """Has somebody the slave side open? (Reading the master gives EIO
        while nobody has.)"""
        if self._master is None:
            return False
        try:
            os.read(self._master, 4096)  # (the bridge sends nothing; drop it)
        except BlockingIOError:
            return True
        except OSError:
            return False
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                self._send_due(self.clock())
            low, high = self.burst_s
            self._stop.wait(float(self._rng.uniform(low, high)))

    def _send_due(self, now: float) -> None:
        listening = self._listening()
        if listening and not self._listened and self.reset_on_open:
            self._boot()  # an Uno resets when its port is opened
        self._listened = listening
        if not self._running:
            return
        listening = listening and not self._muted
        out = bytearray(self._inject) if listening else bytearray()
        self._inject.clear()
        now_us = self._device_us(now)
        while True:
            t_us = self._boot_us + self._next_k * SAMPLE_PERIOD_US
            if t_us + self.wire_latency_us > now_us:  # its last byte is not off the UART yet
                break
            seq = self._next_k - 1
            counts = self._counts(
                self._host_s(t_us)
                if self.waveform_clock == "host"
                else (t_us - self._boot_us) * 1e-6
            )
            self._rows.append((self.boots, seq, self._host_s(t_us), t_us, counts, int(listening)))
            if listening:
                out += encode_frame(TYPE_SAMPLE, seq, t_us, counts)
                self._last_seq_sent = seq
                self.frames_sent += 1
            self._next_k += 1
        if now_us >= self._next_status_us:
            self._next_status_us += STATUS_PERIOD_US
            if listening and self._last_seq_sent is not None:
                out += encode_frame(TYPE_STATUS, self._last_seq_sent, int(now_us) % TIME_MODULUS, 0)
        if out:
            try:
                written = os.write(self._master, out)
            except OSError:  # full (nobody reads fast enough), or just closed
                written = 0
            self.bytes_dropped += len(out) - written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m legdrop_daq.force.arduino_standin",
        description="The force firmware's frames on a pseudo-terminal, for trying the"
        " bridge node without an Arduino.",
    )
    parser.add_argument(
        "--link", required=True, help="path of the port to create, e.g. /tmp/ttyFORCE"
    )
    parser.add_argument("--seconds", type=float, default=0.0, help="run time; 0 = until Ctrl-C")
    parser.add_argument("--mean", type=float, default=512.0, help="mean ADC counts")
    parser.add_argument("--amplitude", type=float, default=300.0, help="sine amplitude, counts")
    parser.add_argument("--frequency", type=float, default=1.0, help="sine frequency, Hz")
    parser.add_argument("--crystal-ppm", type=float, default=0.0)
    args = parser.parse_args(argv)
    standin = ArduinoStandIn(
        lambda t: args.mean + args.amplitude * math.sin(2 * math.pi * args.frequency * t),
        link=args.link,
        crystal_ppm=args.crystal_ppm,
    )
    with standin:
        print(f"force stand-in on {standin.port} (Ctrl-C to stop)", flush=True)
        try:
            deadline = time.monotonic() + args.seconds if args.seconds > 0 else math.inf
            while time.monotonic() < deadline:
                time.sleep(0.1)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
