"""stream_monitor_node: watches the batch streams and says whether they are whole.

Subscribes to legdrop/encoder/samples, legdrop/force/samples and
legdrop/condition; decodes every batch through the contract; prints one line
per stream every report period (samples, rate from the stamps, gaps,
duplicates, flagged samples, rejected batches) and publishes the same figures
on /diagnostics. Use it on the bench to see that acquisition is healthy
before recording, or behind the simulator.

Parameters:
- report_period_s (1.0): console and /diagnostics period;
- duration_s (0 = until Ctrl-C): stop after this long;
- idle_exit_s (0 = never): stop once data has come and then every stream has
  been silent this long (the end of a replay or of a test pattern);
- expect_streams (["encoder", "force"]): the streams that must arrive intact
  for exit status 0;
- summary_path (""): also write the final figures there as JSON.

Exit status: 0 when every expected stream arrived intact, 1 otherwise.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray, String

from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    ENCODER,
    FORCE,
    BatchError,
    BatchStream,
    ConditionError,
    diagnostics_status_name,
    parse_condition,
    rclpy_qos,
)
from legdrop_daq.node_main import run_node
from legdrop_daq.nodes.cdr import rclpy_batches
from legdrop_daq.nodes.intake import Intake
from legdrop_daq.params import declare_float, warn_unknown_parameters

_STREAMS = {stream.name: stream for stream in (ENCODER, FORCE)}
_SHOW_ROWS = 3
#: how often the batches that have come are taken (a report waits no longer)
_INTAKE_PERIOD_S = 0.05


class StreamMonitorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("stream_monitor_node", **kwargs)
        report_period_s = declare_float(
            self,
            "report_period_s",
            1.0,
            "console and /diagnostics period",
            positive=True,
            read_only=True,
        )
        self.duration_s = declare_float(
            self,
            "duration_s",
            0.0,
            "stop after this long; 0 = until Ctrl-C",
            minimum=0.0,
            read_only=True,
        )
        self.idle_exit_s = declare_float(
            self,
            "idle_exit_s",
            0.0,
            "stop once every stream has been silent this long after data came; 0 = never",
            minimum=0.0,
            read_only=True,
        )
        ro = ParameterDescriptor(read_only=True)
        expect = self.declare_parameter("expect_streams", ["encoder", "force"], ro).value
        self.summary_path = self.declare_parameter("summary_path", "", ro).value
        warn_unknown_parameters(self)
        unknown = sorted(set(expect) - set(_STREAMS))
        if unknown:
            raise ValueError(
                f"expect_streams names unknown stream(s) {unknown}; known: {sorted(_STREAMS)}"
            )
        self.expect = list(expect)
        self.health = {name: StreamHealth(stream) for name, stream in _STREAMS.items()}
        self.condition: str | None = None
        self.finished = Future()
        self._start = time.monotonic()
        self._last_data = 0.0
        qos = rclpy_qos(BATCH_QOS)
        # The batches' bytes, decoded by the contract without building messages
        self._decoders = {name: rclpy_batches(stream) for name, stream in _STREAMS.items()}
        # taken every few batches, not one wake each (nodes.intake)
        self._intake = Intake(self, _INTAKE_PERIOD_S)
        for stream in _STREAMS.values():
            self._intake.subscribe(
                Float64MultiArray,
                stream.topic,
                lambda msg, stream=stream: self._on_batch(stream, msg),
                qos,
                raw=True,
            )
        self.create_subscription(
            String, CONDITION_TOPIC, self._on_condition, rclpy_qos(CONDITION_QOS)
        )
        self._diagnostics = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, rclpy_qos(DIAGNOSTICS_QOS)
        )
        self.create_timer(report_period_s, self._report)
        self.create_timer(0.05, self._check_end)

    def _on_batch(self, stream: BatchStream, raw: bytes) -> None:
        health = self.health[stream.name]
        try:
            table = self._decoders[stream.name].decode(raw)
        except BatchError as exc:
            health.reject(exc)
            self.get_logger().error(f"rejected a batch: {exc}")
            return
        if health.samples == 0 and len(table):
            self._show_first_rows(stream, table)
        health.update(table)
        self._last_data = time.monotonic()

    def _show_first_rows(self, stream: BatchStream, table: np.ndarray) -> None:
        lines = [
            f"first {stream.name} samples on {stream.topic}:",
            "    " + "  ".join(f"{c:>14}" for c in stream.columns),
        ]
        for row in table[:_SHOW_ROWS]:
            lines.append("    " + "  ".join(f"{v:14.6f}" for v in row))
        print("\n".join(lines), flush=True)

    def _on_condition(self, msg: String) -> None:
        try:
            condition = parse_condition(msg.data)
        except ConditionError as exc:
            self.get_logger().error(f"ignored an invalid condition: {exc}")
            return
        self.condition = condition.to_json()
        print(f"condition: {self.condition}", flush=True)

    def _report(self) -> None:
        for name in self.expect:
            print(self.health[name].line(), flush=True)
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        for name, health in self.health.items():
            status = DiagnosticStatus(
                name=diagnostics_status_name(self.get_fully_qualified_name(), name),
                hardware_id=name,
            )
            if health.samples == 0:
                status.level = DiagnosticStatus.WARN if name in self.expect else DiagnosticStatus.OK
                status.message = "no samples yet"
            elif health.intact:
                status.level = DiagnosticStatus.OK
                status.message = "intact"
            else:
                status.level = DiagnosticStatus.WARN
                status.message = "samples lost, repeated, reordered or rejected"
            status.values = [KeyValue(key=k, value=str(v)) for k, v in health.summary().items()]
            array.status.append(status)
        self._diagnostics.publish(array)

    def _check_end(self) -> None:
        now = time.monotonic()
        if self.finished.done():
            return
        over_time = self.duration_s > 0 and now - self._start >= self.duration_s
        quiet = self.idle_exit_s > 0 and self._last_data > 0
        if over_time or (quiet and now - self._last_data >= self.idle_exit_s):
            self.finished.set_result(True)

    def finish(self) -> int:
        """Print (and write) the final figures; the exit status."""
        self._intake.take_rest()
        summary = {
            "condition": self.condition,
            "streams": {name: h.summary() for name, h in self.health.items()},
        }
        print("final:", flush=True)
        for name in self.expect:
            print("  " + self.health[name].line(), flush=True)
        if self.summary_path:
            Path(self.summary_path).write_text(json.dumps(summary, indent=2) + "\n")
        return 0 if all(self.health[name].intact for name in self.expect) else 1

    def destroy_node(self) -> None:
        intake = getattr(self, "_intake", None)
        if intake is not None:
            intake.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(StreamMonitorNode, args, prog="stream_monitor_node", events_executor=True)


if __name__ == "__main__":
    sys.exit(main())
