"""encoder_node: the AS5311 hip-height encoder at 8 kHz.

    ros2 run legdrop_daq encoder_node --ros-args --params-file config/bench.yaml

A sampler process (:mod:`legdrop_daq.encoder.sampler`) reads the chip on
absolute deadlines; this node drains its ring every ``publish_period_s``
(20 ms: a wake costs more than a batch's own work), decodes and unwraps the
reads in one pass (:mod:`legdrop_daq.encoder.stream`) and publishes

- legdrop/encoder/samples: every sample, in batches of ``batch_period_s``
  (index, stamp_s, position_m, flags), those of a wake one after the other;
- legdrop/encoder/joint_state: the latest position and a velocity over the
  last batch, at dashboard_rate_hz on the samples' stamps (at most once a
  batch; 0 = off);
- /diagnostics, once a second: achieved rate, late fraction, jitter, lost
  samples, parity errors, status flags, unwrap jumps, magnitude and the
  magnet's state (OK / WARN / ERROR);

and serves ``~/zero`` (std_srvs/Trigger): the current position becomes 0
(the zero_offset_m parameter shows the new value).

Stamps: the sampler stamps each read with CLOCK_MONOTONIC; every batch the
node reads its ROS clock between two monotonic reads and maps monotonic to
ROS time with an offset that follows those readings slowly and steps when
the ROS clock jumps (:class:`~legdrop_daq.encoder.stream.ClockMap`).

Ctrl-C stops the sampler, and the node publishes what is left before it
exits. Missing hardware is one line and exit status 2.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from legdrop_daq.contract import (
    BATCH_PERIOD_S,
    ENCODER,
    ENCODER_JOINT_STATE_TOPIC,
    SLIDER_JOINT,
    STAMP,
    VALUE,
    diagnostics_status_name,
)
from legdrop_daq.encoder import as5311
from legdrop_daq.encoder.backends import BACKENDS, BackendConfig, EncoderHardwareError
from legdrop_daq.encoder.emulator import SineMotion, TrajectoryMotion
from legdrop_daq.encoder.sampler import SLOT_DTYPE, Sampler, SamplerConfig
from legdrop_daq.encoder.stream import ClockMap, EncoderPipeline
from legdrop_daq.nodes.main import run_node
from legdrop_daq.nodes.params import (
    check_float,
    declare_batch_periods,
    declare_float,
    declare_int,
    declare_nice,
    declare_string,
    warn_unknown_parameters,
)
from legdrop_daq.nodes.periodic import Periodic
from legdrop_daq.nodes.sensor_streams import batch_count, sensor_streams

#: Batches one drain publishes at most; a backlog goes out over several drains
#: (three per batch period: twice real time). Bursts of ten per drain lost
#: batches on a loaded machine: a subscriber that falls behind by a reliable
#: keep-last(100) history loses the oldest.
#: Time one drain may spend publishing a backlog (after a stall) before it
#: lets the other callbacks run; the rest goes out at the next drain.
_DRAIN_BUDGET_S = 0.05
#: A backlog goes out at most this many times faster than real time, so that
#: subscribers (DDS keeps 1000 batches for each) take it as it comes.
_CATCH_UP_FACTOR = 4.0

_LEVEL = {
    as5311.MagnetState.OK: DiagnosticStatus.OK,
    as5311.MagnetState.WARN: DiagnosticStatus.WARN,
    as5311.MagnetState.ERROR: DiagnosticStatus.ERROR,
}


class EncoderNode(Node):
    def __init__(self, *, handle_signals: bool = False, **kwargs: Any) -> None:
        """Declare the parameters, start the sampler, create the publishers.

        Long because each of the node's thirty parameters is declared, with
        its range and whether it may change at run time, where it is used.
        """
        super().__init__("encoder_node", **kwargs)
        declare_nice(self)
        ro = {"read_only": True}  # acts at start only: ros2 param set refuses it
        backend = declare_string(
            self, "backend", "spidev", "spidev, gpio or emulated", choices=tuple(BACKENDS), **ro
        )
        bus = declare_int(self, "bus", 0, "spidev bus: /dev/spidev<bus>.<device>",
                          minimum=0, maximum=255, **ro)  # fmt: skip
        device = declare_int(self, "device", 0, "spidev chip select", minimum=0, maximum=255, **ro)
        clock_hz = declare_int(self, "clock_hz", 1_000_000, "SPI clock, 1..1000000 Hz",
                               minimum=1, maximum=1_000_000, **ro)  # fmt: skip
        spi_mode = declare_int(self, "spi_mode", 2, "SPI mode: 2 (recommended) or 3",
                               minimum=0, maximum=3, **ro)  # fmt: skip
        gpio_chip = declare_string(self, "gpio_chip", "/dev/gpiochip0", "GPIO chip", **ro)
        line = {"minimum": -1, "maximum": 1023, **ro}
        csn_line = declare_int(self, "csn_line", -1, "GPIO line for CSn; -1 = SPI chip select",
                               **line)  # fmt: skip
        clk_line = declare_int(self, "clk_line", -1, "gpio backend: CLK line", **line)
        do_line = declare_int(self, "do_line", -1, "gpio backend: DO line", **line)
        self.rate_hz = declare_float(
            self, "rate_hz", ENCODER.rate_hz, "samples per second, up to 50000",
            positive=True, maximum=50_000.0, **ro,
        )  # fmt: skip
        batch_period_s, publish_period_s = declare_batch_periods(self, BATCH_PERIOD_S)
        zero_offset_m = declare_float(self, "zero_offset_m", 0.0, "strip position reported as 0")
        direction = declare_int(self, "direction", 1, "+1 or -1: sign of the position")
        if direction not in (1, -1):
            raise ValueError(f"parameter direction must be 1 or -1, got {direction}")
        self.joint_name = declare_string(
            self, "joint_name", SLIDER_JOINT, "joint of legdrop/encoder/joint_state", **ro
        )
        if not self.joint_name:
            raise ValueError("parameter joint_name must not be empty")
        dashboard_rate_hz = declare_float(
            self, "dashboard_rate_hz", 100.0, "joint_state rate, at most one per batch; 0 = off",
            minimum=0.0, maximum=1000.0, **ro,
        )  # fmt: skip
        rt_priority = declare_int(self, "rt_priority", 0, "sampler SCHED_FIFO priority; 0 = off",
                                  minimum=0, maximum=99, **ro)  # fmt: skip
        cpu = declare_int(self, "cpu", -1, "pin the sampler to this CPU; -1 = any",
                          minimum=-1, maximum=1023, **ro)  # fmt: skip
        spin_s = declare_float(
            self, "spin_s", 50e-6, "busy-wait before each deadline; >= 1/rate_hz: never sleep",
            minimum=0.0, maximum=1.0, **ro,
        )  # fmt: skip
        max_catch_up_s = declare_float(
            self, "max_catch_up_s", 1.0, "read missed deadlines up to this far behind",
            minimum=0.0, maximum=60.0, **ro,
        )  # fmt: skip
        magnitude_period_s = declare_float(
            self, "magnitude_period_s", 1.0, "field magnitude read period; 0 = at start only",
            minimum=0.0, maximum=3600.0, **ro,
        )  # fmt: skip
        self.duration_s = declare_float(
            self, "duration_s", 0.0, "stop after this long; 0 = until Ctrl-C", minimum=0.0, **ro
        )
        motion: Any = SineMotion(
            amplitude_m=declare_float(self, "emulated_amplitude_m", 0.006, "emulated motion, m",
                                      minimum=0.0, maximum=10.0, **ro),
            frequency_hz=declare_float(self, "emulated_frequency_hz", 0.04, "emulated motion, Hz",
                                       minimum=0.0, maximum=1000.0, **ro),
            offset_m=declare_float(self, "emulated_offset_m", 0.0, "emulated motion, m",
                                   minimum=-10.0, maximum=10.0, **ro),
        )  # fmt: skip
        trajectory = declare_string(
            self, "emulated_trajectory", "",
            "emulated chip: .npz trajectory (t_s, position_m) to follow instead of the sine", **ro,
        )  # fmt: skip
        trajectory_start_s = declare_float(
            self, "emulated_start_s", 0.0,
            "node-clock time (s) of the trajectory's t = 0; 0 = when the node starts",
            minimum=0.0, **ro,
        )  # fmt: skip
        if trajectory:
            if trajectory_start_s == 0.0:
                trajectory_start_s = self.get_clock().now().nanoseconds * 1e-9
            motion = TrajectoryMotion.from_file(trajectory, trajectory_start_s)
        bit_error_rate = declare_float(
            self, "emulated_bit_error_rate", 0.0, "emulated chip: bit flip probability, 0..1",
            minimum=0.0, maximum=1.0, **ro,
        )  # fmt: skip
        self.wait_for_subscribers = declare_int(
            self, "wait_for_subscribers", 0,
            "publish once this many subscribers listen (the ring holds 8 s meanwhile)",
            minimum=0, maximum=1000, **ro,
        )  # fmt: skip
        warn_unknown_parameters(self)
        self.clock_map = ClockMap()
        self.clock_map.start([self._clock_reading() for _ in range(7)])
        # The emulated chip's motion runs on the node's clock as the stamps map it,
        # so that a test can compare positions with motion(stamp).
        offset_s = self.clock_map.offset_ns * 1e-9
        config = SamplerConfig(
            backend=BackendConfig(
                backend=backend, bus=bus, device=device, clock_hz=clock_hz, spi_mode=spi_mode,
                gpio_chip=gpio_chip, csn_line=csn_line, clk_line=clk_line, do_line=do_line,
                motion=motion, emulated_time_offset_s=offset_s,
                emulated_bit_error_rate=bit_error_rate,
            ),
            rate_hz=self.rate_hz, spin_s=spin_s, max_catch_up_s=max_catch_up_s,
            magnitude_period_s=magnitude_period_s, rt_priority=rt_priority, cpu=cpu,
        )  # fmt: skip
        self._batch_size = max(1, round(self.rate_hz * batch_period_s))
        self._batch_period_s = batch_period_s
        self._last_publish = time.monotonic()
        self.sampler = Sampler(config)
        info = self.sampler.info
        for warning in info.warnings:
            self.get_logger().warning(warning)
        self.device = info.device
        self.pipeline = EncoderPipeline(
            info.position_format,
            t0_ns=info.t0_ns,
            period_ns=info.period_ns,
            zero_offset_m=zero_offset_m,
            direction=direction,
        )
        self._magnitude: int | None = None
        self._magnitude_seq = 0
        self._last_table = np.empty((0, 4))
        self._backlog = np.empty(0, dtype=SLOT_DTYPE)
        self._error = ""
        self._stop_requested = False
        self._started = time.monotonic()
        self._period_start = time.monotonic()
        self.published = 0
        self.finished = Future()

        # batches published as their CDR bytes, built without a message object
        streams = sensor_streams(self, ENCODER, JointState, ENCODER_JOINT_STATE_TOPIC)
        self._cdr, self._batches = streams.cdr, streams.batches
        self._joint_state, self._diagnostics = streams.dashboard, streams.diagnostics
        self.create_service(Trigger, "~/zero", self._zero)
        self.add_on_set_parameters_callback(self._check_parameters)
        self._work_lock = threading.Lock()
        # The drain every 20 ms runs in a thread of its own (the executor
        # waking for it would cost more than the batches, nodes.periodic); what
        # the executor's callbacks share with it is guarded by _work_lock.
        self._drainer = Periodic(
            publish_period_s,
            self._drain,
            on_error=self._drain_failed,
            lock=self._work_lock,
            name="encoder-drain",
        )
        # The joint state goes out with the batch whose stamps reach its next
        # due time: a timer of its own would wake the executor as often again.
        self._joint_state_period_s = 1.0 / dashboard_rate_hz if dashboard_rate_hz > 0 else 0.0
        self._joint_state_due = -math.inf
        self.create_timer(1.0, self._publish_diagnostics)
        if handle_signals and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._on_signal)
            signal.signal(signal.SIGTERM, self._on_signal)
        self.get_logger().info(
            f"sampling {self.device} at {self.rate_hz:g} Hz"
            f" (frame: {info.position_format.nbits} bits, word shifted by"
            f" {info.position_format.shift}), sampler pid {info.pid}"
        )
        self._drainer.start()

    # -- signals: stop at the next drain, with the context still valid -----

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._stop_requested = True
        # A second Ctrl-C interrupts at once.
        signal.signal(signal.SIGINT, signal.default_int_handler)

    # -- sampling ----------------------------------------------------------

    def _clock_reading(self) -> tuple[int, int, int]:
        before = time.monotonic_ns()
        ros_ns = self.get_clock().now().nanoseconds
        return ros_ns, before, time.monotonic_ns()

    def _read_clock(self) -> None:
        step = self.clock_map.update(*self._clock_reading())
        if step is not None:
            self.get_logger().warning(
                f"the node clock jumped by {step * 1e-9:+.6f} s against the monotonic clock;"
                " stamps follow it"
            )

    def _drain(self) -> None:
        if self.finished.done():
            return
        self._read_clock()
        if self.wait_for_subscribers:
            if self._batches.get_subscription_count() < self.wait_for_subscribers:
                return self._check_sampler()
            self.wait_for_subscribers = 0
        self._publish_batch(self.sampler.drain())
        self._check_sampler()

    def _drain_failed(self, exc: BaseException) -> None:
        self._error = f"draining the sampler failed: {type(exc).__name__}: {exc}"
        self.get_logger().error(self._error)
        if not self.finished.done():
            self.finished.set_result(False)

    def _check_sampler(self) -> None:
        for kind, payload in self.sampler.messages():
            if kind == "stopped" and payload.get("error"):
                self._error = payload["error"]
        if not self.sampler.alive():
            self._error = self._error or "the sampler process ended unexpectedly"
            self.get_logger().error(self._error)
            self.finished.set_result(False)
        elif self._stop_requested or (
            self.duration_s > 0 and time.monotonic() - self._started >= self.duration_s
        ):
            self.finished.set_result(True)

    def _publish_batch(self, slots: np.ndarray, budget_s: float = _DRAIN_BUDGET_S) -> bool:
        """Publish drained slots in batches of the usual size; True when none are left.

        The slots of a wake go through the pipeline in one pass and out as
        the batches they make (two of ``batch_period_s`` at the default 20
        ms), none left waiting for the next wake. After a stall (or while
        waiting for subscribers) the ring holds more than a wake's worth.
        Batches go out until the backlog is empty, or ``_CATCH_UP_FACTOR``
        times the batches due since the last drain are out, or ``budget_s``
        has been spent: a node that was held up catches up at a few times
        real time whenever its drains come (a fixed number per drain would
        fall further behind when the drains come late), and no faster, so
        that its subscribers are not flooded.
        """
        if len(slots):
            self._backlog = np.concatenate((self._backlog, slots)) if len(self._backlog) else slots
        start = time.monotonic()
        # batches due since the last drain, and as many again per catch-up factor
        due = (start - self._last_publish) / self._batch_period_s
        allowed = max(3, int(_CATCH_UP_FACTOR * due))
        self._last_publish = start
        size = self._batch_size
        while allowed > 0 and time.monotonic() - start < budget_s:
            n = len(self._backlog)
            if not n:
                return True
            # as many batches as the slots make (a rest under half a batch
            # goes with the last one), up to those still allowed
            count = min(allowed, batch_count(n, size))
            take = n if count * size >= n - size // 2 else count * size
            block, self._backlog = self._backlog[:take], self._backlog[take:]
            lost_before = self.pipeline.stats.lost
            table = self.pipeline.process(block, self.clock_map)
            lost = self.pipeline.stats.lost - lost_before
            if lost:
                self.get_logger().warning(f"{lost} samples lost before index {int(table[0, 0])}")
            for part in np.array_split(table, count):
                self._batches.publish(self._cdr.encode(part))
                self.published += len(part)
                self._last_table = part
                self._joint_state_if_due(part)
            allowed -= count
        return not len(self._backlog)

    def _joint_state_if_due(self, batch: np.ndarray) -> None:
        if not self._joint_state_period_s or not len(batch):
            return
        stamp = float(batch[-1, STAMP])
        period = self._joint_state_period_s
        if stamp < self._joint_state_due - 2 * period:
            self._joint_state_due = stamp  # the node clock stepped back: start again
        # (half a period early is on time: a batch may end a sample short)
        if stamp >= self._joint_state_due - 0.5 * period:
            # on a grid of the period, without catching up missed ones
            self._joint_state_due = max(self._joint_state_due + period, stamp)
            self._publish_joint_state()

    # -- dashboard, diagnostics, zero ---------------------------------------

    def _publish_joint_state(self) -> None:
        table = self._last_table
        good = table[np.isfinite(table[:, VALUE])]
        if not len(good):
            return
        msg = JointState()
        msg.header.stamp = Time(nanoseconds=round(good[-1, STAMP] * 1e9)).to_msg()
        msg.name = [self.joint_name]
        msg.position = [float(good[-1, VALUE])]
        span = good[-1, STAMP] - good[0, STAMP]
        velocity = (good[-1, VALUE] - good[0, VALUE]) / span if span > 0 else 0.0
        msg.velocity = [float(velocity)]
        self._joint_state.publish(msg)

    def _publish_diagnostics(self) -> None:
        with self._work_lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self) -> None:
        if self.finished.done():
            return
        seq, _, frame, skipped = self.sampler.magnitude()
        if seq and seq != self._magnitude_seq:
            self._magnitude_seq = seq
            fmt = self.sampler.info.magnitude_format
            reading = as5311.decode(fmt.word(frame), magnitude=True)
            ok = fmt.lead_ok(frame) and not reading.flags & as5311.INVALID_FLAGS
            self._magnitude = reading.magnitude if ok else None
        now = time.monotonic()
        elapsed = now - self._period_start
        self._period_start = now
        period = self.pipeline.stats.period()
        stats = self.pipeline.stats
        late_fraction = period.late / period.samples if period.samples else 0.0
        status = DiagnosticStatus(
            name=diagnostics_status_name(self.get_fully_qualified_name(), "AS5311"),
            hardware_id=self.device,
        )
        if self._error:
            status.level, status.message = DiagnosticStatus.ERROR, self._error
        elif period.samples == 0:
            status.level, status.message = DiagnosticStatus.ERROR, "no samples"
        elif period.magnet is not as5311.MagnetState.OK:
            status.level = _LEVEL[period.magnet]
            status.message = f"magnet {period.magnet.value}"
        elif period.lost or period.parity_errors or period.unwrap_jumps or late_fraction > 1e-3:
            status.level, status.message = DiagnosticStatus.WARN, "samples late, lost or corrupt"
        else:
            status.level, status.message = DiagnosticStatus.OK, "sampling"
        values = {
            "rate_hz": f"{period.rate_hz:.2f}",
            "samples_in_period": period.samples,
            "period_s": f"{elapsed:.3f}",
            "late_fraction": f"{late_fraction:.6f}",
            "jitter_p50_us": f"{period.jitter_us[0]:.1f}",
            "jitter_p99_us": f"{period.jitter_us[1]:.1f}",
            "jitter_max_us": f"{period.jitter_us[2]:.1f}",
            "lost": period.lost,
            "parity_errors": period.parity_errors,
            "unwrap_jumps": period.unwrap_jumps,
            "magnet": period.magnet.value,
            "magnitude": "unknown" if self._magnitude is None else self._magnitude,
            "magnitude_reads_without_slack": skipped,
            "samples_total": stats.samples,
            "late_total": stats.late,
            "lost_total": stats.lost,
            "parity_errors_total": stats.parity_errors,
            "unwrap_jumps_total": stats.unwrap_jumps,
            "zero_offset_m": f"{self.pipeline.zero_offset_m:.9f}",
            "direction": self.pipeline.direction,
        }
        for name, count in sorted(period.flag_counts.items()):
            values[f"flag_{name}"] = count
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def _zero(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._work_lock:
            zero = self.pipeline.last_strip_m
        if zero is None:
            response.success, response.message = False, "no valid reading yet"
            return response
        self.set_parameters([Parameter("zero_offset_m", Parameter.Type.DOUBLE, zero)])
        response.success = True
        response.message = f"zero set: strip position {zero:.9f} m is now position 0"
        self.get_logger().info(response.message)
        return response

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # (no _work_lock: the drain reads each of the two once per batch)
        fixed = {"zero_offset_m", "direction"}
        for p in parameters:
            if p.name not in fixed:
                continue
            try:
                if p.name == "zero_offset_m":
                    value = check_float(p.name, p.value)
                    self.pipeline.zero_offset_m = value
                else:
                    if p.value not in (1, -1) or isinstance(p.value, bool):
                        raise ValueError(f"parameter direction must be 1 or -1, got {p.value!r}")
                    self.pipeline.direction = int(p.value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # -- end -----------------------------------------------------------------

    def finish(self) -> int:
        """Stop the sampler, publish the rest, say what was published; exit status."""
        self._drainer.stop()
        if not self.finished.done():
            self.finished.set_result(True)  # the timers stand still from here
        result = self.sampler.stop()
        self._read_clock()
        slots = self.sampler.drain()
        while not self._publish_batch(slots):
            slots = slots[:0]
            self._batches.wait_for_all_acked(Duration(seconds=1.0))
        self._batches.wait_for_all_acked(Duration(seconds=2.0))
        error = self._error or result.get("error", "")
        stats = self.pipeline.stats
        self.get_logger().info(
            f"stopped: published {self.published} samples"
            f" (index 0..{self.pipeline.next_index - 1}),"
            f" late {stats.late}, lost {stats.lost}, parity errors {stats.parity_errors},"
            f" unwrap jumps {stats.unwrap_jumps}"
        )
        self.sampler.close()
        if error:
            self.get_logger().error(error)
            return 1
        return 0

    def destroy_node(self) -> None:
        drainer = getattr(self, "_drainer", None)
        if drainer is not None:
            drainer.stop()
        sampler = getattr(self, "sampler", None)
        if sampler is not None:
            sampler.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(
        lambda: EncoderNode(handle_signals=True),
        args,
        prog="encoder_node",
        startup_errors=(ValueError, EncoderHardwareError),
    )


if __name__ == "__main__":
    sys.exit(main())
