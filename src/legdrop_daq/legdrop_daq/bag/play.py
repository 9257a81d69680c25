"""legdrop-play: publish a bag's messages with their original timing.

    legdrop-play BAG [--rate R] [--clock] [--loop] [--delay S]
                 [--wait-for-subscribers N] [--topics T ...]
                 [--ros-args ...]

For a pip-only install without ``ros2 bag``. Reads a rosbag2 bag (mcap or
sqlite3) with rosbags and publishes every message, as the serialised bytes
stored in the bag, at its recorded time scaled by 1/R, with the contract's
QoS on legdrop topics. ``--clock`` also publishes /clock with the bag's time,
for nodes with use_sim_time (the sample stamps inside the batches are on the
recording's clock, so an analysis node with use_sim_time sees consistent
times). ``--loop`` starts again at the end: consumers see time jump back.
``--delay`` waits before the first message so that subscribers are matched;
``--wait-for-subscribers N`` waits instead until N subscribers listen to
every batch topic of the bag (then the delay counts from there).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rosbags.highlevel import AnyReader, AnyReaderError
from rosgraph_msgs.msg import Clock

from legdrop_daq.bag.files import BagError
from legdrop_daq.bag.record import message_class
from legdrop_daq.contract import ENCODER, FORCE, ContractError, rclpy_qos, topic_spec
from legdrop_daq.nodes.main import run_node

_TICK_S = 0.001
_CLOCK_PERIOD_S = 0.01


def open_bag(path: str) -> AnyReader:
    """An opened rosbags reader of ``path``, or BagError with a reason."""
    folder = Path(path)
    if not folder.exists():
        raise BagError(f"{folder} does not exist")
    try:
        reader = AnyReader([folder])
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise BagError(f"{folder} is not a readable rosbag2 bag: {exc}") from None
    return reader


class PlayerNode(Node):
    def __init__(self, options: argparse.Namespace) -> None:
        """``options``: the parsed command line (bag, rate, clock, loop, delay, topics)."""
        super().__init__("legdrop_player")
        bag, rate, topics = options.bag, options.rate, options.topics
        if not rate > 0:
            raise ValueError(f"--rate must be > 0, got {rate}")
        self.reader = open_bag(bag)
        self.connections = [
            c for c in self.reader.connections if topics is None or c.topic in topics
        ]
        if not self.connections:
            raise BagError(f"{bag}: no messages to play")
        self.publishers_by_topic: dict[str, Any] = {}
        for connection in self.connections:
            if connection.topic in self.publishers_by_topic:
                continue
            try:
                qos = rclpy_qos(topic_spec(connection.topic).qos)
            except ContractError:
                qos = QoSProfile(depth=100)
            self.publishers_by_topic[connection.topic] = self.create_publisher(
                message_class(connection.msgtype), connection.topic, qos
            )
        self.clock_publisher = self.create_publisher(Clock, "/clock", 10) if options.clock else None
        self.rate, self.loop = rate, options.loop
        self.published = 0
        self.rounds = 0
        self.finished = Future()
        self._messages: Iterator[Any] | None = None
        self._pending: Any = None
        self._delay_s = options.delay
        self._wait_for = options.wait_for_subscribers
        self._batch_publishers = [
            p for topic, p in self.publishers_by_topic.items()
            if topic_is_batch(topic)
        ]  # fmt: skip
        self._start_wall: float | None = (
            None if self._wait_for else time.monotonic() + self._delay_s
        )
        self._last_clock = 0.0
        self._bag_start = self.reader.start_time
        self.get_logger().info(
            f"playing {bag}: {sum(c.msgcount for c in self.connections)} messages on"
            f" {len(self.publishers_by_topic)} topics,"
            f" {(self.reader.end_time - self.reader.start_time) * 1e-9:.1f} s at rate {rate:g}"
        )
        self.create_timer(_TICK_S, self._tick)

    def _bag_now(self, wall: float) -> int:
        assert self._start_wall is not None
        return self._bag_start + int((wall - self._start_wall) * self.rate * 1e9)

    def _tick(self) -> None:
        wall = time.monotonic()
        if self._start_wall is None:
            if all(p.get_subscription_count() >= self._wait_for for p in self._batch_publishers):
                self._start_wall = wall + self._delay_s
            return
        if wall < self._start_wall or self.finished.done():
            return
        now_ns = self._bag_now(wall)
        if self.clock_publisher is not None and wall - self._last_clock >= _CLOCK_PERIOD_S:
            self._last_clock = wall
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(now_ns, 1_000_000_000)
            self.clock_publisher.publish(msg)
        if self._messages is None:
            self._messages = self.reader.messages(connections=self.connections)
        while True:
            if self._pending is None:
                self._pending = next(self._messages, None)
                if self._pending is None:
                    self._end_of_bag(wall)
                    return
            connection, stamp, data = self._pending
            if stamp > now_ns:
                return
            self.publishers_by_topic[connection.topic].publish(bytes(data))
            self.published += 1
            self._pending = None

    def _end_of_bag(self, wall: float) -> None:
        self.rounds += 1
        if self.loop:
            self.get_logger().info(f"end of the bag (round {self.rounds}): again from the start")
            self._messages = None
            self._start_wall = wall
            return
        for publisher in self.publishers_by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=5.0))
        self.finished.set_result(True)

    def finish(self) -> int:
        self.reader.close()
        print(f"legdrop-play: published {self.published} messages", flush=True)
        return 0


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="legdrop-play", description="Publish a bag's messages with their original timing."
    )
    parser.add_argument("bag", help="rosbag2 bag folder (mcap or sqlite3)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--clock", action="store_true", help="publish /clock with bag time")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument(
        "--delay", type=float, default=1.0, metavar="S",
        help="seconds to wait before the first message (default 1)",
    )  # fmt: skip
    parser.add_argument(
        "--wait-for-subscribers", type=int, default=0, metavar="N",
        help="start once N subscribers listen to every batch topic of the bag",
    )  # fmt: skip
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    return parser.parse_args(remove_ros_args(argv)[1:])


def topic_is_batch(topic: str) -> bool:
    """True for the two full-rate batch topics (also under a namespace)."""
    try:
        return topic_spec(topic).name in (ENCODER.topic, FORCE.topic)
    except ContractError:
        return False


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    options = parse_args(argv)
    return run_node(
        lambda: PlayerNode(options),
        argv,
        prog="legdrop-play",
        startup_errors=(ValueError, BagError),
    )


if __name__ == "__main__":
    sys.exit(main())
