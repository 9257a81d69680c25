"""pattern_node: publishes the test pattern on both batch topics.

A signal generator for checking the transport, a recorder or a dashboard
without the bench: legdrop/encoder/samples at 8 kHz and legdrop/force/samples
at 1 kHz in 10 ms batches, each value a known function of its sample index
(see :mod:`legdrop_sim.pattern`). Stamps come from the node clock.

Parameters: encoder_rate_hz (8000), force_rate_hz (1000), batch_period_s
(0.01), duration_s (0 = until Ctrl-C; otherwise publish exactly
duration_s * rate samples per stream and exit), wait_for_subscribers (start
the pattern only once this many subscribers listen to each batch topic).
"""

from __future__ import annotations

import sys
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray

from legdrop_daq.contract import BATCH_PERIOD_S, BATCH_QOS, ENCODER, FORCE, rclpy_qos
from legdrop_daq.node_main import run_node
from legdrop_daq.params import declare_float, declare_int, warn_unknown_parameters
from legdrop_sim.pattern import PatternSource


class PatternNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pattern_node", **kwargs)
        self.encoder_rate_hz = declare_float(
            self,
            "encoder_rate_hz",
            ENCODER.rate_hz,
            "encoder samples per second",
            positive=True,
            read_only=True,
        )
        self.force_rate_hz = declare_float(
            self,
            "force_rate_hz",
            FORCE.rate_hz,
            "force samples per second",
            positive=True,
            read_only=True,
        )
        batch_period_s = declare_float(
            self,
            "batch_period_s",
            BATCH_PERIOD_S,
            "time span of one batch",
            positive=True,
            read_only=True,
        )
        self.duration_s = declare_float(
            self,
            "duration_s",
            0.0,
            "seconds of pattern; 0 = until Ctrl-C",
            minimum=0.0,
            read_only=True,
        )
        self.wait_for_subscribers = declare_int(
            self,
            "wait_for_subscribers",
            0,
            "start once this many subscribers listen to each batch topic",
            minimum=0,
            read_only=True,
        )
        warn_unknown_parameters(self)
        qos = rclpy_qos(BATCH_QOS)
        self._streams = [
            (
                self.create_publisher(Float64MultiArray, ENCODER.topic, qos),
                ENCODER,
                self.encoder_rate_hz,
            ),
            (self.create_publisher(Float64MultiArray, FORCE.topic, qos), FORCE, self.force_rate_hz),
        ]
        self._sources: list[PatternSource] | None = None
        self.finished = Future()
        self._timer = self.create_timer(batch_period_s, self._tick)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        if self.finished.done():
            return
        if self._sources is None:
            if any(
                pub.get_subscription_count() < self.wait_for_subscribers
                for pub, _, _ in self._streams
            ):
                return
            t0 = self._now()
            self._sources = [PatternSource(stream, rate, t0) for _, stream, rate in self._streams]
            self.get_logger().info(
                f"publishing the test pattern: encoder {self.encoder_rate_hz:g} Hz,"
                f" force {self.force_rate_hz:g} Hz"
                + (f" for {self.duration_s:g} s" if self.duration_s > 0 else "")
            )
        now = self._now()
        complete = True
        for (publisher, stream, rate), source in zip(self._streams, self._sources, strict=True):
            limit = round(self.duration_s * rate) if self.duration_s > 0 else None
            table = source.due(now, limit)
            if len(table):
                publisher.publish(stream.to_rclpy(table))
            complete &= limit is not None and source.next_index >= limit
        if complete:
            for publisher, _, _ in self._streams:
                # Reliable QoS: do not exit before the subscribers have it all.
                publisher.wait_for_all_acked(Duration(seconds=5.0))
            self.get_logger().info(
                "test pattern complete: "
                + ", ".join(f"{s.stream.name} {s.next_index} samples" for s in self._sources)
            )
            self.finished.set_result(True)


def main(args: list[str] | None = None) -> int:
    return run_node(PatternNode, args, prog="pattern_node")


if __name__ == "__main__":
    sys.exit(main())
