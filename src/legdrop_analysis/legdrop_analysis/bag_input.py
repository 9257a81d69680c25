"""Reading legdrop topics from rosbag2 bags (mcap and sqlite3) with rosbags.

No ROS runtime: rosbags' AnyReader opens the bag, finds its topics and
deserialises messages; each batch then goes through the contract's own
checks (:meth:`legdrop_daq.contract.BatchStream.from_msg`), exactly as a
live batch does. The messages of a bag of one indexed MCAP file are read
by :mod:`legdrop_analysis.mcap_chunks` (the same messages in the same
order, several times faster); any other bag by rosbags.

Topics are matched by their name's end, so a bag of a namespaced bench
(``/bench2/legdrop/encoder/samples``) is read too; each namespace is a bench
of its own.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from legdrop_analysis.mcap_chunks import McapChunks, McapLayoutError
from legdrop_daq.contract import CONDITION_TOPIC, ENCODER, FORCE, topic_spec

#: (role, topic suffix, expected message type), types from the contract
TOPICS = tuple(
    (role, topic, topic_spec(topic).msgtype)
    for role, topic in (("encoder", ENCODER.topic), ("force", FORCE.topic),
                        ("condition", CONDITION_TOPIC))
)  # fmt: skip


class BagError(Exception):
    """A bag that cannot be read (missing, not a bag, damaged); one line."""


@dataclass
class BagTopic:
    role: str  # "encoder", "force" or "condition"
    namespace: str  # "" or e.g. "/bench2"
    topic: str
    connection: Any
    count: int


@dataclass
class BagContents:
    path: Path
    topics: list[BagTopic]
    problems: list[str] = field(default_factory=list)  # wrong types, ...
    start_ns: int = 0
    end_ns: int = 0

    @property
    def namespaces(self) -> list[str]:
        return sorted({t.namespace for t in self.topics})


def legdrop_topics(path: Path, connections: Any) -> tuple[list[BagTopic], list[str]]:
    """The bag's connections that the analysis reads (under any namespace), and
    one line per legdrop topic that has the wrong type."""
    topics: list[BagTopic] = []
    problems: list[str] = []
    for conn in connections:
        for role, suffix, msgtype in TOPICS:
            ns = _namespace_of(conn.topic, suffix)
            if ns is None:
                continue
            if conn.msgtype != msgtype:
                problems.append(
                    f"{path}: topic {conn.topic} has type {conn.msgtype},"
                    f" expected {msgtype}: not read"
                )
                continue
            topics.append(BagTopic(role, ns, conn.topic, conn, conn.msgcount))
    return topics, problems


def _namespace_of(topic: str, suffix: str) -> str | None:
    name = topic.lstrip("/")
    if name == suffix:
        return ""
    if name.endswith("/" + suffix):
        return "/" + name[: -len(suffix) - 1]
    return None


@dataclass
class MessageRun:
    """Consecutive messages (log-time order) whose data lie in one buffer.

    Message i is on ``topics[topic[i]]``, logged at ``log_ns[i]``, and its
    raw CDR bytes are ``records[start[i]:stop[i]]``.
    """

    records: bytes | memoryview
    topics: list[BagTopic]
    topic: np.ndarray
    log_ns: np.ndarray
    start: np.ndarray
    stop: np.ndarray

    def __len__(self) -> int:
        return len(self.topic)

    def raw(self, i: int) -> bytes:
        return bytes(self.records[int(self.start[i]) : int(self.stop[i])])


def message_runs(
    messages: Iterable[tuple[BagTopic, int, bytes]], topics: list[BagTopic], size: int = 512
) -> Iterator[MessageRun]:
    """Runs of ``size`` messages of a (topic, log time, raw) sequence."""
    index = {id(t): i for i, t in enumerate(topics)}
    batch: list[tuple[BagTopic, int, bytes]] = []

    def run() -> MessageRun:
        lengths = np.fromiter((len(m[2]) for m in batch), dtype=np.int64, count=len(batch))
        stop = np.cumsum(lengths)
        return MessageRun(
            records=b"".join(m[2] for m in batch),
            topics=topics,
            topic=np.fromiter((index[id(m[0])] for m in batch), dtype=np.int64, count=len(batch)),
            log_ns=np.fromiter((m[1] for m in batch), dtype=np.int64, count=len(batch)),
            start=stop - lengths,
            stop=stop,
        )

    for message in messages:
        batch.append(message)
        if len(batch) >= size:
            yield run()
            batch = []
    if batch:
        yield run()


class BagReader:
    """One bag open for reading (a context manager)."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such file or directory")
        try:
            self._reader = AnyReader(
                [self.path], default_typestore=get_typestore(Stores.ROS2_JAZZY)
            )
            self._reader.open()
        except (AnyReaderError, Exception) as exc:  # rosbags raises many kinds
            raise BagError(f"{self.path}: not a readable rosbag2 bag ({_one_line(exc)})") from None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        # Closing a damaged bag must not hide the error that came before.
        with contextlib.suppress(Exception):
            self._reader.close()

    def contents(self) -> BagContents:
        topics, problems = legdrop_topics(self.path, self._reader.connections)
        return BagContents(
            self.path, topics, problems, self._reader.start_time, self._reader.end_time
        )

    def runs(self, topics: list[BagTopic]) -> Iterator[MessageRun]:
        """The messages on ``topics`` in log-time order, in runs (a chunk at a time)."""
        fast = self._mcap_chunks(topics)
        if fast is None:
            yield from message_runs(self.messages(topics), topics)
            return
        chunks, by_channel = fast
        position = {id(t): i for i, t in enumerate(topics)}
        lookup = np.full(1 << 16, -1, dtype=np.int64)
        for cid, topic in by_channel.items():
            lookup[cid] = position[id(topic)]
        with chunks:
            for records, messages in chunks.chunks(set(by_channel)):
                yield MessageRun(
                    records=records,
                    topics=topics,
                    topic=lookup[messages["channel"]],
                    log_ns=messages["log_ns"].astype(np.int64),
                    start=messages["start"],
                    stop=messages["stop"],
                )

    def messages(self, topics: list[BagTopic]) -> Iterator[tuple[BagTopic, int, bytes]]:
        """(topic, log time ns, raw CDR bytes) in log-time order (read by rosbags)."""
        by_conn = {id(t.connection): t for t in topics}
        for conn, timestamp, raw in self._reader.messages(
            connections=[t.connection for t in topics]
        ):
            yield by_conn[id(conn)], timestamp, raw

    def _mcap_chunks(self, topics: list[BagTopic]) -> tuple[McapChunks, dict[int, BagTopic]] | None:
        """The fast reader and channel id -> topic, if this bag is one it takes."""
        if self.path.is_file():
            files = [self.path] if self.path.suffix == ".mcap" else []
        else:
            names = [p for p in self.path.iterdir() if p.name != "metadata.yaml"]
            files = [p for p in names if p.suffix == ".mcap"]
            if len(files) != len(names):
                return None  # sqlite3, file-compressed or split in a way not handled here
        if len(files) != 1:
            return None
        try:
            chunks = McapChunks(files[0])
        except (McapLayoutError, OSError, struct.error, UnicodeDecodeError):
            return None
        wanted = {(t.topic, t.connection.msgtype): t for t in topics}
        by_channel: dict[int, BagTopic] = {}
        seen: set[tuple[str, str]] = set()
        for channel in chunks.channels.values():
            key = (channel.topic, channel.msgtype)
            if key in seen or channel.encoding != "cdr":
                by_channel = {}
                break
            seen.add(key)
            if key in wanted:
                by_channel[channel.id] = wanted[key]
        if len(by_channel) != len(wanted):
            chunks.close()
            return None
        return chunks, by_channel

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
