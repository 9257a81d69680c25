"""legdrop-record: record the legdrop topics into a rosbag2 bag, losing nothing.

    legdrop-record OUT_DIR [--storage mcap|sqlite3] [--topics T ...]
                   [--duration S] [--ros-args ...]

For a pip-only install without ``ros2 bag``. Subscribes to every topic of the
contract (or those named) with the contract's reliable QoS (transient local
for the condition, so the condition in force is in every bag), stores each
message as the serialised bytes that arrived, stamped with the node clock at
arrival (as rosbag2 does), and on Ctrl-C, SIGTERM or the end of --duration
closes the bag cleanly.

The count check at the end reads the bag back and compares the number of
messages per topic with the number received, and checks the sample indices
of both batch streams for gaps (samples lost before they reached the
recorder). Exit status 0 when the bag holds everything and no index gap was
seen, 1 otherwise, 2 when recording could not start.

One namespace per bench: ``legdrop-record OUT --ros-args -r __ns:=/bench2``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rosbags.highlevel import AnyReader
from std_msgs.msg import Float64MultiArray

from legdrop_daq.bag.files import STORAGES, BagError, BagWriter
from legdrop_daq.contract import ENCODER, FORCE, TOPICS, BatchError, BatchStream, rclpy_qos
from legdrop_daq.nodes.main import run_node

_STATUS_PERIOD_S = 5.0


def message_class(msgtype: str) -> Any:
    """The rclpy class of a ROS 2 type name such as ``std_msgs/msg/String``."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class BatchIndexCheck:
    """Counts samples and index gaps of one batch stream as it is recorded."""

    def __init__(self, stream: BatchStream) -> None:
        self.stream = stream
        self.samples = 0
        self.gaps = 0
        self.missing = 0
        self.malformed = 0
        self.last_index: int | None = None

    def update(self, data: bytes) -> str | None:
        """Account for one serialised batch; a warning text for a new gap, or None."""
        try:
            table = self.stream.from_msg(deserialize_message(data, Float64MultiArray))
        except BatchError as exc:
            self.malformed += 1
            return f"malformed batch recorded as it came: {exc}"
        if not len(table):
            return None
        self.samples += len(table)
        first = int(table[0, 0])
        warning = None
        if self.last_index is not None and first > self.last_index + 1:
            lost = first - self.last_index - 1
            self.gaps += 1
            self.missing += lost
            warning = f"{self.stream.topic}: {lost} samples lost before index {first}"
        self.last_index = max(int(table[-1, 0]), self.last_index or 0)
        return warning


class RecorderNode(Node):
    def __init__(
        self, out_dir: str, storage: str, topics: list[str] | None, duration_s: float
    ) -> None:
        super().__init__("legdrop_recorder")
        specs = [s for s in TOPICS if topics is None or s.name in topics]
        unknown = sorted(set(topics or []) - {s.name for s in TOPICS})
        if unknown:
            raise ValueError(
                f"not legdrop topics: {', '.join(unknown)}"
                f" (known: {', '.join(s.name for s in TOPICS)})"
            )
        self.bag = BagWriter(out_dir, storage).__enter__()
        self.received: dict[str, int] = {}
        self.checks: dict[str, BatchIndexCheck] = {}
        for spec in specs:
            resolved = self.resolve_topic_name(spec.name)
            self.create_subscription(
                message_class(spec.msgtype),
                spec.name,
                lambda data, topic=resolved: self._on_message(topic, data),
                rclpy_qos(spec.qos),
                raw=True,
            )
            self.received[resolved] = 0
            for stream in (ENCODER, FORCE):
                if spec.name == stream.topic:
                    self.checks[resolved] = BatchIndexCheck(stream)
        self.finished = Future()
        if duration_s > 0:
            self.create_timer(duration_s, lambda: self.finished.set_result(True))
        self.create_timer(_STATUS_PERIOD_S, self._status)
        self.get_logger().info(
            f"recording {len(specs)} topics into {self.bag.path} ({storage}); Ctrl-C to stop"
        )

    def _on_message(self, topic: str, data: bytes) -> None:
        self.bag.write_raw(topic, self.get_clock().now().nanoseconds, data)
        self.received[topic] += 1
        check = self.checks.get(topic)
        if check is not None:
            warning = check.update(data)
            if warning:
                self.get_logger().warning(warning)

    def _status(self) -> None:
        parts = [f"{'/'.join(t.split('/')[-2:])} {n}" for t, n in self.received.items() if n]
        self.get_logger().info("recorded: " + (", ".join(parts) or "nothing yet"))

    def finish(self) -> int:
        self.bag.close()
        try:
            with AnyReader([self.bag.path]) as reader:
                in_bag = {c.topic: c.msgcount for c in reader.connections}
        except Exception as exc:  # any failure to read the bag back is reported
            print(f"legdrop-record: the bag {self.bag.path} cannot be read back: {exc}")
            return 1
        status = 0
        print(f"legdrop-record: {self.bag.path}")
        for topic, count in self.received.items():
            stored = in_bag.get(topic, 0)
            line = f"  {topic}: {count} received, {stored} in the bag"
            if stored != count:
                line += "  MISMATCH"
                status = 1
            check = self.checks.get(topic)
            if check is not None:
                line += f", {check.samples} samples"
                if check.gaps or check.malformed:
                    line += f", {check.missing} lost in {check.gaps} gaps"
                    line += f", {check.malformed} malformed" if check.malformed else ""
                    status = 1
            print(line)
        return status


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="legdrop-record", description="Record the legdrop topics into a rosbag2 bag."
    )
    parser.add_argument("out_dir", help="new folder for the bag")
    parser.add_argument("--storage", choices=sorted(STORAGES), default="mcap")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    parser.add_argument(
        "--duration", type=float, default=0.0, metavar="S", help="stop after S seconds"
    )
    return parser.parse_args(remove_ros_args(argv)[1:])


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    options = parse_args(argv)
    return run_node(
        lambda: RecorderNode(options.out_dir, options.storage, options.topics, options.duration),
        argv,
        prog="legdrop-record",
        startup_errors=(ValueError, BagError),
    )


if __name__ == "__main__":
    sys.exit(main())
