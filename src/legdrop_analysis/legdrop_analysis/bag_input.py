"""Reading legdrop topics from rosbag2 bags (mcap and sqlite3) with rosbags.

No ROS runtime: rosbags' AnyReader opens the bag, yields the messages in
log-time order and deserialises them (5 us for an encoder batch, measured:
a direct CDR reader would not be faster); each batch then goes through the
contract's own checks (:meth:`legdrop_daq.contract.BatchStream.from_msg`),
exactly as a live batch does.

Topics are matched by their name's end, so a bag of a namespaced bench
(``/bench2/legdrop/encoder/samples``) is read too; each namespace is a bench
of its own.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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

    def messages(self, topics: list[BagTopic]) -> Iterator[tuple[BagTopic, int, bytes]]:
        """(topic, log time ns, raw CDR bytes) in log-time order."""
        by_conn = {id(t.connection): t for t in topics}
        for conn, timestamp, raw in self._reader.messages(
            connections=[t.connection for t in topics]
        ):
            yield by_conn[id(conn)], timestamp, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
