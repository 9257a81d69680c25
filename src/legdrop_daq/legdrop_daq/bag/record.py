"""legdrop-record: record the legdrop topics into a rosbag2 bag, losing nothing.

    legdrop-record OUT_DIR [--storage mcap|sqlite3] [--topics T ...]
                   [--duration S] [--nice N] [--ros-args ...]

For a pip-only install without ``ros2 bag``. Subscribes to every topic of the
contract (or those named) with the contract's reliable QoS (transient local
for the condition, so the condition in force is in every bag), stores each
message as the serialised bytes that arrived, stamped with the time DDS
received it (the node clock under use_sim_time, as rosbag2 does), and on
Ctrl-C, SIGTERM or the end of --duration takes what is still on its way
(until nothing has come for 0.3 s, at most 5 s) and closes the bag cleanly.

Every 50 ms the node takes what has arrived (``legdrop_daq.nodes.intake``)
and only queues it; a writer thread stores it, so a slow disk holds up
neither DDS nor the count. The bag reaches the file at
least every 0.25 s and the disk every 0.5 s (:mod:`legdrop_daq.bag.storage`):
killed (SIGKILL, a power cut), the recorder loses at most that much (and
what DDS held for its next take, 50 ms), and
``legdrop-analyze`` and ``legdrop-play`` read what is left. When the disk is
full or the file-size limit is reached it says so in one line, closes the
bag with what it holds (summary and metadata.yaml) and exits with status 1.

The count check at the end reads the bag back and compares the number of
messages per topic with the number received, and checks the sample indices
of both batch streams for gaps (samples lost before they reached the
recorder). Exit status 0 when the bag holds everything and no index gap was
seen, 1 otherwise, 2 when recording could not start.

One namespace per bench: ``legdrop-record OUT --ros-args -r __ns:=/bench2``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import queue
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rosbags.highlevel import AnyReader

from legdrop_daq.bag.files import STORAGES, BagError, BagFullError, BagWriter
from legdrop_daq.cli import ArgumentParser, int_range, non_negative
from legdrop_daq.contract import (
    ENCODER,
    FORCE,
    TOPICS,
    BatchError,
    BatchStream,
    rclpy_qos,
)
from legdrop_daq.nodes.cdr import rclpy_batches
from legdrop_daq.nodes.intake import Intake
from legdrop_daq.nodes.main import run_node
from legdrop_daq.nodes.priority import NICE_MAX, NICE_MIN, name_this_thread, set_process_nice

_STATUS_PERIOD_S = 5.0
#: How often the stop conditions are looked at.
_STOP_CHECK_S = 0.1
#: At the stop, take messages until none has come for this long ...
_QUIET_S = 0.3
#: ... but no longer than this.
_DRAIN_MAX_S = 5.0
#: An idle writer syncs the bag this often (so that it holds what came).
_IDLE_SYNC_S = 0.05
#: How often the messages that have come are taken from DDS ...
_INTAKE_PERIOD_S = 0.05
#: ... which keeps at least this many of each topic meanwhile (the reader's
#: own history: a second of legdrop/contact, whose contract depth is 100).
_READER_DEPTH = 1000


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
        self._cdr = rclpy_batches(stream)

    def update(self, data: bytes) -> str | None:
        """Account for one serialised batch; a warning text for a new gap, or None."""
        try:
            table = self._cdr.decode(data)
        except BatchError as exc:
            self.malformed += 1
            return f"malformed batch recorded as it came: {exc}"
        if not len(table):
            return None
        if not np.isfinite(table[:, 0]).all():
            self.malformed += 1
            return (
                f"malformed batch recorded as it came: {self.stream.topic}: an index is not finite"
            )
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
        self,
        out_dir: str,
        storage: str,
        topics: list[str] | None,
        duration_s: float,
        *,
        nice: int = 0,
        handle_signals: bool = False,
    ) -> None:
        super().__init__("legdrop_recorder")
        specs = [s for s in TOPICS if topics is None or s.name in topics]
        unknown = sorted(set(topics or []) - {s.name for s in TOPICS})
        if unknown:
            raise ValueError(
                f"not legdrop topics: {', '.join(unknown)}"
                f" (known: {', '.join(s.name for s in TOPICS)})"
            )
        if nice:
            warning = set_process_nice(nice)
            if warning:
                self.get_logger().warning(warning)
        self.bag = BagWriter(out_dir, storage).__enter__()
        self.received: dict[str, int] = {}
        self.not_stored: dict[str, int] = {}
        self.checks: dict[str, BatchIndexCheck] = {}
        self._queue: queue.SimpleQueue[tuple[str, int, bytes] | None] = queue.SimpleQueue()
        self._last_arrival = time.monotonic()
        self._stop_reason: str | None = None
        self._stopping_since: float | None = None
        self.full: str | None = None
        # Taken every few batches, not one wake per message (nodes.intake),
        # each stamped with the time DDS received it.
        self._intake = Intake(self, _INTAKE_PERIOD_S)
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        for spec in specs:
            resolved = self.resolve_topic_name(spec.name)
            self._intake.subscribe(
                message_class(spec.msgtype),
                spec.name,
                lambda data, info, topic=resolved: self._on_message(topic, data, info),
                rclpy_qos(dataclasses.replace(spec.qos, depth=max(spec.qos.depth, _READER_DEPTH))),
                raw=True,
                with_info=True,
            )
            self.received[resolved] = 0
            self.not_stored[resolved] = 0
            for stream in (ENCODER, FORCE):
                if spec.name == stream.topic:
                    self.checks[resolved] = BatchIndexCheck(stream)
        self.finished = Future()
        self._deadline = time.monotonic() + duration_s if duration_s > 0 else math.inf
        self.create_timer(_STOP_CHECK_S, self._check_stop)
        self.create_timer(_STATUS_PERIOD_S, self._status)
        # The intake waits for the interpreter lock while the writer holds
        # it: hand it over every millisecond rather than every five.
        sys.setswitchinterval(0.001)
        self._writer = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._writer.start()
        if handle_signals and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._on_signal)
            signal.signal(signal.SIGTERM, self._on_signal)
        self.get_logger().info(
            f"recording {len(specs)} topics into {self.bag.path} ({storage}); Ctrl-C to stop"
        )

    # -- arrival (the intake's callbacks): queue only --------------------------

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        # the arrival on the node's clock, as rosbag2 stamps it: DDS's receive
        # time (system clock); under use_sim_time the replay's clock now, less
        # how long the message waited for this take
        stamp_ns = info["received_timestamp"]
        if self._sim_time:
            stamp_ns = self.get_clock().now().nanoseconds - (time.time_ns() - stamp_ns)
        self._queue.put((topic, stamp_ns, data))
        self.received[topic] += 1
        self._last_arrival = time.monotonic()

    # -- the writer thread -----------------------------------------------------

    def _write_loop(self) -> None:
        name_this_thread("bag-writer")
        bag = self.bag
        while True:
            try:
                item = self._queue.get(timeout=_IDLE_SYNC_S)
            except queue.Empty:
                item = ()
            if item is None:
                return
            try:
                if not item:
                    bag.sync_if_due()
                    continue
                topic, stamp_ns, data = item
                if self.full is not None:
                    self.not_stored[topic] += 1
                    continue
                try:
                    bag.write_raw(topic, stamp_ns, data)
                except BagFullError:
                    self.not_stored[topic] += 1
                    raise
                check = self.checks.get(topic)
                if check is not None:
                    warning = check.update(data)
                    if warning:
                        self.get_logger().warning(warning)
            except BagFullError as exc:
                self.full = str(exc)
            except Exception as exc:  # the writer must not die silently
                self.full = f"{bag.path}: cannot write ({type(exc).__name__}: {exc})"

    # -- stopping --------------------------------------------------------------

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._stop_reason = signal.Signals(signum).name
        # A second Ctrl-C interrupts at once.
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def _check_stop(self) -> None:
        now = time.monotonic()
        if self.full is not None:
            if not self.finished.done():
                self.finished.set_result(True)
            return
        if self._stop_reason is None and now >= self._deadline:
            self._stop_reason = "the end of --duration"
        if self._stop_reason is None:
            return
        if self._stopping_since is None:
            self._stopping_since = now
            self.get_logger().info(
                f"stopping ({self._stop_reason}): taking what is still on its way"
            )
        quiet = now - self._last_arrival >= _QUIET_S
        if (quiet or now - self._stopping_since >= _DRAIN_MAX_S) and not self.finished.done():
            self.finished.set_result(True)

    def _status(self) -> None:
        parts = [f"{'/'.join(t.split('/')[-2:])} {n}" for t, n in self.received.items() if n]
        self.get_logger().info("recorded: " + (", ".join(parts) or "nothing yet"))

    def finish(self) -> int:
        self._intake.take_rest()
        self._queue.put(None)
        self._writer.join()
        if self.full is not None:
            print(f"legdrop-record: {self.full}", file=sys.stderr, flush=True)
        try:
            self.bag.close()
        except BagError as exc:
            print(f"legdrop-record: {exc}", file=sys.stderr, flush=True)
            return 1
        try:
            with AnyReader([self.bag.path]) as reader:
                in_bag = {c.topic: c.msgcount for c in reader.connections}
        except Exception as exc:  # any failure to read the bag back is reported
            print(f"legdrop-record: the bag {self.bag.path} cannot be read back: {exc}")
            return 1
        status = 1 if self.full is not None else 0
        print(f"legdrop-record: {self.bag.path}")
        for topic, count in self.received.items():
            stored = in_bag.get(topic, 0)
            line = f"  {topic}: {count} received, {stored} in the bag"
            if self.not_stored[topic]:
                line += f" ({self.not_stored[topic]} after the disk was full)"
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
    parser = ArgumentParser(
        prog="legdrop-record", description="Record the legdrop topics into a rosbag2 bag."
    )
    parser.add_argument("out_dir", help="new folder for the bag (must not exist)")
    parser.add_argument(
        "--storage", choices=sorted(STORAGES), default="mcap",
        help="rosbag2 storage: mcap (one .mcap file) or sqlite3 (one .db3 file)",
    )  # fmt: skip
    parser.add_argument(
        "--topics", nargs="+", metavar="TOPIC",
        help=f"only these topics (default: all of {', '.join(s.name for s in TOPICS)})",
    )  # fmt: skip
    parser.add_argument(
        "--duration", type=non_negative, default=0.0, metavar="S",
        help="stop after S seconds; 0 = until Ctrl-C or SIGTERM",
    )  # fmt: skip
    parser.add_argument(
        "--nice", type=int_range(NICE_MIN, NICE_MAX), default=0, metavar="N",
        help="niceness of the recorder's process, -20..19; below 0 gives it a larger share"
        " of a busy machine and needs permission; 0 = as started",
    )  # fmt: skip
    return parser.parse_args(remove_ros_args(argv)[1:])


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    options = parse_args(argv)
    return run_node(
        lambda: RecorderNode(
            options.out_dir, options.storage, options.topics, options.duration,
            nice=options.nice, handle_signals=True,
        ),
        argv,
        prog="legdrop-record",
        startup_errors=(ValueError, BagError),
        events_executor=True,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
