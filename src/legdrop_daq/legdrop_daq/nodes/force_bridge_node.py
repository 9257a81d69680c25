"""force_bridge_node: the Arduino force channel on legdrop/force/samples.

Reads the frames of DESIGN.md section 5 from the Arduino's USB serial port
(a pyserial reader thread that only empties the port and notes when each
chunk came), and with each batch parses what was read, maps device time to
this node's clock and counts to newtons (:mod:`legdrop_daq.force.bridge`),
and publishes

- legdrop/force/samples: every sample, in batches of ``batch_period_s``,
  those of a wake (every ``publish_period_s``, 20 ms) one after the other;
- legdrop/force/wrench: force.z at ``dashboard_rate_hz``, each message the
  sample of largest magnitude in its window of 1 / dashboard_rate_hz s
  (:mod:`legdrop_daq.force.peaks`: no impact peak is lost), stamped with
  that sample; 1000 (the force rate) or more = every sample;
- /diagnostics: link state, rate, CRC errors, gaps, resyncs, device
  overruns, clock offset and drift, once a second.

Service ``~/tare`` (std_srvs/Trigger): the mean of the next ``tare_samples``
samples becomes the zero (parameter ``zero_n`` is set to it).

A port that is missing or vanishes: one line on the log, ERROR in
/diagnostics, a retry every ``retry_period_s``; the node resumes when the
device is back and flags the first sample after the outage SAMPLES_LOST.
With ``open_timeout_s`` > 0 it exits (status 1) instead if the port has not
opened that long after start.

    ros2 run legdrop_daq force_bridge_node --ros-args \\
        --params-file config/bench.yaml -p newtons_per_volt:=<your sensor's>
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from std_srvs.srv import Trigger

from legdrop_daq.contract import (
    BATCH_PERIOD_S,
    FORCE,
    FORCE_WRENCH_TOPIC,
    diagnostics_status_name,
    stamp_parts,
)
from legdrop_daq.force.bridge import ForceBridge, Tare
from legdrop_daq.force.calibration import UNO_DEFAULT_REFERENCE_V, ForceCalibration
from legdrop_daq.force.peaks import Peak, PeakKeeper
from legdrop_daq.force.protocol import BAUD
from legdrop_daq.force.serial_link import LinkState, SerialLink, pyserial_opener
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

_CALIBRATION = ("newtons_per_volt", "zero_n", "adc_reference_v")
_DIAGNOSTICS_PERIOD_S = 1.0


class ForceBridgeNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        """Parameters, publishers, timers and the serial link: wiring only,
        long because each parameter is declared here with its description."""
        super().__init__("force_bridge_node", **kwargs)
        declare_nice(self)
        ro = {"read_only": True}  # acts at start only: ros2 param set refuses it
        self.port = declare_string(self, "port", "/dev/ttyACM0", "the Arduino's serial port", **ro)
        if not self.port:
            raise ValueError("parameter port must not be empty")
        self.baud = declare_int(self, "baud", BAUD, "serial baud rate (the firmware's)",
                                minimum=1, maximum=4_000_000, **ro)  # fmt: skip
        self.declare_parameter(
            "newtons_per_volt",
            math.nan,
            ParameterDescriptor(
                description="your force sensor's calibration, N per volt at the ADC input",
                dynamic_typing=True,
            ),
        )
        declare_float(self, "zero_n", 0.0, "force at 0 counts offset; set by ~/tare")
        declare_float(
            self, "adc_reference_v", UNO_DEFAULT_REFERENCE_V, "ADC reference voltage", positive=True
        )
        calibration = self._calibration(self._values())
        batch_period_s, publish_period_s = declare_batch_periods(self, BATCH_PERIOD_S)
        dashboard_rate_hz = declare_float(
            self, "dashboard_rate_hz", 100.0,
            "legdrop/force/wrench rate (peak of each window, at most one per sample);"
            " >= 1000 = every sample; 0 = off",
            minimum=0.0, maximum=1e6, **ro,
        )  # fmt: skip
        self.tare_samples = declare_int(
            self, "tare_samples", 200, "samples averaged by ~/tare", minimum=1, maximum=60_000, **ro
        )
        retry_period_s = declare_float(
            self, "retry_period_s", 1.0, "time between attempts to open the port",
            positive=True, maximum=3600.0, **ro,
        )  # fmt: skip
        self.open_timeout_s = declare_float(
            self,
            "open_timeout_s",
            0.0,
            "exit (status 1) if the port has not opened this long after start; 0 = retry forever",
            minimum=0.0,
            read_only=True,
        )
        reader_rt_priority = declare_int(
            self, "reader_rt_priority", 0,
            "SCHED_FIFO priority of the serial reader thread, 1..99; 0 = normal scheduling",
            minimum=0, maximum=99, **ro,
        )  # fmt: skip
        self.frame_id = declare_string(
            self, "frame_id", "force_plate", "frame of legdrop/force/wrench", **ro
        )
        usb_latency_s = declare_float(
            self,
            "usb_latency_s",
            0.0,
            "least latency of the USB serial path beyond the frame's own bytes",
            minimum=0.0,
            maximum=1.0,
            read_only=True,
        )
        warn_unknown_parameters(self)

        self.bridge = ForceBridge(calibration, baud=self.baud, usb_latency_s=usb_latency_s)
        self._lock = threading.Lock()
        self._rows: list[np.ndarray] = []
        self._chunks: list[tuple[bytes, float]] = []  # read, not parsed yet
        self._peaks = PeakKeeper(dashboard_rate_hz) if dashboard_rate_hz > 0 else None
        self._pending_peaks: list[Peak] = []
        self._batch_period_s = batch_period_s
        self._batch_rows = max(1.0, FORCE.rate_hz * batch_period_s)  # samples in a batch
        self._tare: Tare | None = None
        self._tare_done = threading.Event()
        self._link_message = "not started"
        self._lost_at: float | None = None
        self._started = time.monotonic()
        self._window = self._figures()
        self._window_time = time.monotonic()
        self.exit_status = 0
        self.finished = Future()

        # batches published as their CDR bytes, built without a message object
        streams = sensor_streams(self, FORCE, WrenchStamped, FORCE_WRENCH_TOPIC)
        self._cdr, self._samples_pub = streams.cdr, streams.batches
        self._wrench_pub, self._diagnostics_pub = streams.dashboard, streams.diagnostics
        self.create_service(Trigger, "~/tare", self._on_tare)
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._apply_change)
        # every 20 ms: a thread of its own, the executor waking for it would
        # cost more than the batches (nodes.periodic)
        self._batcher = Periodic(
            publish_period_s,
            self._publish_batch,
            on_error=self._batches_failed,
            name="force-batches",
        )
        self.create_timer(_DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

        self.link = SerialLink(
            pyserial_opener(self.port, self.baud),
            on_data=self._on_data,
            on_state=self._on_link_state,
            on_closed=self._on_port_closed,
            clock=self._now,
            retry_period_s=retry_period_s,
            name=self.port,
            rt_priority=reader_rt_priority,
        )
        self.get_logger().info(
            f"force bridge on {self.port} at {self.baud} baud:"
            f" {calibration.newtons_per_volt:g} N/V, zero {calibration.zero_n:g} N,"
            f" reference {calibration.adc_reference_v:g} V"
        )
        self.link.start()
        self._batcher.start()

    # -- parameters ------------------------------------------------------

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in _CALIBRATION}

    @staticmethod
    def _calibration(values: dict[str, Any]) -> ForceCalibration:
        npv = values["newtons_per_volt"]
        if isinstance(npv, float) and math.isnan(npv):
            raise ValueError(
                "parameter newtons_per_volt is not set: give your force sensor's calibration"
                " (-p newtons_per_volt:=... or in the params file); the design has no such figure"
            )
        return ForceCalibration(
            newtons_per_volt=check_float("newtons_per_volt", npv),
            zero_n=check_float("zero_n", values["zero_n"]),
            adc_reference_v=check_float(
                "adc_reference_v", values["adc_reference_v"], positive=True
            ),
        )

    def _check_change(self, parameters: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in parameters if p.name in _CALIBRATION})
        fixed = [p.name for p in parameters if p.name not in (*_CALIBRATION, "use_sim_time")]
        if fixed:
            return SetParametersResult(
                successful=False, reason=f"{', '.join(fixed)} can only be set at start"
            )
        try:
            self._calibration(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters: list[Parameter]) -> None:
        if any(p.name in _CALIBRATION for p in parameters):
            calibration = self._calibration(self._values())
            with self._lock:
                self._take_chunks()  # what came before the change keeps the old one
                self.bridge.set_calibration(calibration)

    # -- reader thread ---------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_data(self, chunks: list[tuple[bytes, float]]) -> None:
        # The reader only empties the port and notes when each chunk came;
        # the frames are parsed with the next batch (_take_chunks), several
        # chunks in one pass: per wake of the reader that cost more than the
        # reading.
        with self._lock:
            self._chunks += chunks

    def _take_chunks(self) -> None:
        """Parse the chunks the reader has handed over (with the lock held)."""
        chunks, self._chunks = self._chunks, []
        self._keep(self.bridge.receive_chunks(chunks))
        if self._tare is not None and self._tare.done:
            self._tare = None
            self._tare_done.set()

    def _on_port_closed(self, receive_s: float) -> None:
        with self._lock:
            self._take_chunks()
            self._keep(self.bridge.port_closed(receive_s))

    def _keep(self, rows: np.ndarray) -> None:
        if len(rows):
            self._rows.append(rows)
            if self._peaks is not None:
                self._pending_peaks += self._peaks.add(rows)

    def _on_link_state(self, state: LinkState, message: str) -> None:
        if self.link.priority_warning:
            self.get_logger().warning(self.link.priority_warning)
            self.link.priority_warning = ""
        retry = f"retrying every {self.link.retry_period_s:g} s"
        if state is LinkState.OPEN:
            if self._lost_at is not None:
                away = time.monotonic() - self._lost_at
                message += f" again after {away:.1f} s; the gap is flagged in the samples"
            self._lost_at = None
            self.get_logger().info(message)
        elif state is LinkState.LOST:
            self._lost_at = time.monotonic()
            self.get_logger().error(f"{message}; {retry}")
        else:
            self.get_logger().error(f"{message}; {retry}")
        self._link_message = message

    # -- timers ------------------------------------------------------------

    def _publish_batch(self) -> None:
        with self._lock:
            self._take_chunks()
            rows, self._rows = self._rows, []
            peaks, self._pending_peaks = self._pending_peaks, []
            if self._peaks is not None:
                # A window the stream left behind (it paused) goes out; USB
                # serial delivers in bursts of up to 16 ms: allow for three
                # batch periods.
                peaks += self._peaks.flush(self._now() - 3 * self._batch_period_s)
        if rows:
            table = np.concatenate(rows)
            # the wake's samples as the batches they make (two at the defaults)
            for part in np.array_split(table, batch_count(len(table), self._batch_rows)):
                self._samples_pub.publish(self._cdr.encode(part))
        for stamp_s, force_n in peaks:
            self._publish_wrench(stamp_s, force_n)
        if (
            self.open_timeout_s > 0
            and self.link.opens == 0
            and time.monotonic() - self._started > self.open_timeout_s
            and not self.finished.done()
        ):
            self.get_logger().error(
                f"{self.port} did not open within open_timeout_s = {self.open_timeout_s:g} s:"
                f" {self._link_message}"
            )
            self.exit_status = 1
            self.finished.set_result(True)

    def _batches_failed(self, exc: BaseException) -> None:
        self.get_logger().error(f"publishing batches failed: {type(exc).__name__}: {exc}")
        self.exit_status = 1
        if not self.finished.done():
            self.finished.set_result(True)

    def _publish_wrench(self, stamp_s: float, force_n: float) -> None:
        msg = WrenchStamped()
        sec, nanosec = stamp_parts(stamp_s)
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        msg.header.frame_id = self.frame_id
        msg.wrench.force.z = force_n
        self._wrench_pub.publish(msg)

    def _figures(self) -> dict[str, Any]:
        bridge = self.bridge
        parser = bridge.parser
        return {
            "samples": bridge.samples,
            "lost": bridge.lost,
            "gaps": bridge.gaps,
            "crc_errors": parser.crc_errors,
            "bytes_skipped": parser.bytes_skipped,
            "resyncs": parser.resyncs,
            "rejected_frames": parser.rejected,
            "device_restarts": bridge.unwrap.restarts,
            "device_overruns": bridge.unwrap.overruns,
            "saturated": bridge.saturated,
        }

    def _publish_diagnostics(self) -> None:
        with self._lock:
            figures = self._figures()
            estimate = self.bridge.clock.estimate
            settled = self.bridge.clock.settled
            zero_n = self.bridge.calibration.zero_n
        now = time.monotonic()
        window = {k: v - self._window.get(k, 0) for k, v in figures.items()}
        span = now - self._window_time
        self._window, self._window_time = figures, now
        rate = window["samples"] / span if span > 0 else 0.0
        state = self.link.state

        status = DiagnosticStatus(
            name=diagnostics_status_name(self.get_fully_qualified_name(), "force"),
            hardware_id=self.port,
        )
        problems = []
        if state is not LinkState.OPEN:
            status.level = DiagnosticStatus.ERROR
            problems.append(f"port {state.value}: {self._link_message}")
        else:
            if window["samples"] == 0:
                problems.append("no samples from the device")
            for key, what in (
                ("lost", "samples lost"),
                ("crc_errors", "CRC errors"),
                ("resyncs", "resyncs"),
                ("device_overruns", "device overruns"),
                ("saturated", "saturated samples"),
            ):
                if window[key] > 0:
                    problems.append(f"{window[key]} {what}")
            if window["samples"] and not settled:
                problems.append("clock mapping settling")
            status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = "; ".join(problems) if problems else "receiving"
        values: dict[str, Any] = {
            "link": state.value,
            "port": self.port,
            "rate_hz": f"{rate:.1f}",
            **figures,
            "clock_offset_s": f"{estimate.offset_s:.6f}" if estimate else "",
            "clock_drift_ppm": f"{estimate.drift * 1e6:.2f}" if estimate else "",
            "clock_settled": settled,
            "zero_n": f"{zero_n:.6g}",
            "port_opens": self.link.opens,
        }
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    # -- tare ----------------------------------------------------------------

    def _on_tare(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        """Average the next tare_samples samples (parsed with the batches;
        this waits, a few tenths of a second, with the batches kept)."""
        with self._lock:
            self._take_chunks()  # the tare takes the samples that come after the request
            tare = self.bridge.start_tare(self.tare_samples)
            self._tare_done.clear()
            self._tare = tare
        self.get_logger().info(f"tare: averaging the next {self.tare_samples} samples")
        timeout_s = self.tare_samples * 1e-3 + 3.0
        if not self._tare_done.wait(timeout_s):
            with self._lock:
                self._tare = self.bridge.tare = None
            tare.error = (
                f"only {len(tare.values)} of {tare.samples} samples came within"
                f" {timeout_s:g} s ({self._link_message})"
            )
        if tare.error:
            response.success = False
            response.message = f"tare failed: {tare.error}"
            self.get_logger().error(response.message)
        else:
            assert tare.zero_n is not None
            # The bridge uses it already; the parameter says so too.
            self.set_parameters([Parameter("zero_n", value=tare.zero_n)])
            response.success = True
            response.message = f"zero_n = {tare.zero_n:.6g} N (mean of {len(tare.values)} samples)"
            self.get_logger().info(response.message)
        return response

    # -- end -----------------------------------------------------------------

    def finish(self) -> int:
        self._batcher.stop()
        self.link.stop()
        with self._lock:
            self._take_chunks()
            rows, self._rows = self._rows, []
        if rows:
            table = np.concatenate(rows)
            try:
                self._samples_pub.publish(FORCE.to_rclpy(table))
            except Exception:  # Ctrl-C shut the ROS context down first
                print(
                    f"force_bridge_node: the last {len(table)} samples (from index"
                    f" {int(table[0, 0])}) came after the end and were not published",
                    file=sys.stderr,
                )
        return self.exit_status

    def destroy_node(self) -> None:
        batcher = getattr(self, "_batcher", None)
        if batcher is not None:
            batcher.stop()
        link = getattr(self, "link", None)
        if link is not None:
            link.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(ForceBridgeNode, args, prog="force_bridge_node")


if __name__ == "__main__":
    sys.exit(main())
