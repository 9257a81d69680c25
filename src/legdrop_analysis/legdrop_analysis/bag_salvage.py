"""Reading what a damaged or truncated rosbag2 bag still holds.

A recorder that dies (power lost on the bench Pi, a full disk) leaves an
mcap file without its summary and footer, and a bag folder without
metadata.yaml; rosbags then refuses to open it. The data before the damage
is still there:

- mcap: the file is a sequence of records (opcode u8, length u64, body);
  channels and schemas are defined before the messages that use them, and
  messages sit in chunks (uncompressed, lz4 or zstd). :class:`SalvageReader`
  walks the records from the start and stops at the first one that is cut
  or unreadable;
- sqlite3: the messages table is read with Python's sqlite3 module, which
  reads a database whose last pages are missing as far as it can.

It offers the interface of :class:`legdrop_analysis.bag_input.BagReader`
(contents, messages, runs, deserialize), so the offline analysis feeds what it
yields through the same path. Messages come in file order.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from legdrop_analysis.bag_input import (
    BagContents,
    BagError,
    BagTopic,
    MessageRun,
    legdrop_topics,
    message_runs,
)

MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("string runs past its record")
    return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n


def _files(path: Path, suffix: str) -> list[Path]:
    if path.is_file():
        return [path] if path.suffix == suffix else []
    return sorted(path.glob(f"*{suffix}"))


class SalvageReader:
    """A damaged bag, read as far as it goes (see the module doc)."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self.damage: str | None = None
        self._mcap = _files(self.path, ".mcap")
        self._db3 = _files(self.path, ".db3")
        if not self._mcap and not self._db3:
            raise BagError(f"{self.path}: no .mcap or .db3 file to read")
        self._channels: dict[tuple[int, int], SimpleNamespace] = {}
        self._scanned = False

    def __enter__(self) -> SalvageReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        pass

    # ----------------------------------------------------------- records

    def _mcap_records(self, data: memoryview) -> Iterator[tuple[int, memoryview, bool]]:
        """(opcode, body, whole) of each record; a cut last record comes with
        whole = False (an uncompressed chunk can still be read up to the cut)."""
        if bytes(data[:8]) != MAGIC:
            raise BagError(f"{self.path}: not an mcap file")
        pos = 8
        while pos < len(data):
            if pos + 9 > len(data):
                self.damage = "the file ends inside a record header"
                return
            op = data[pos]
            (length,) = _U64.unpack_from(data, pos + 1)
            body_at = pos + 9
            if body_at + length > len(data):
                self.damage = "the file ends inside a record"
                yield op, data[body_at:], False
                return
            yield op, data[body_at : body_at + length], True
            pos = body_at + length

    def _chunk_records(
        self, body: memoryview, whole: bool
    ) -> Iterator[tuple[int, memoryview, bool]]:
        pos = 8 + 8  # start and end times
        (size,) = _U64.unpack_from(body, pos)
        pos += 8 + 4  # uncompressed size, crc
        compression, pos = _string(body, pos)
        (n,) = _U64.unpack_from(body, pos)
        pos += 8
        records = body[pos : pos + n]
        if compression:
            if not whole:
                return  # a cut compressed chunk cannot be read
            from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

            if compression not in DECOMPRESSORS:
                raise ValueError(f"unknown chunk compression {compression!r}")
            records = memoryview(DECOMPRESSORS[compression](bytes(records), size))
        inner = 0
        while inner + 9 <= len(records):
            op = records[inner]
            (length,) = _U64.unpack_from(records, inner + 1)
            start = inner + 9
            if start + length > len(records):
                if whole:
                    raise ValueError("a chunk record runs past its chunk")
                return  # the cut
            yield op, records[start : start + length], True
            inner = start + length

    def _walk_mcap(self, index: int, path: Path) -> Iterator[tuple[SimpleNamespace, int, bytes]]:
        data = memoryview(path.read_bytes())
        schemas: dict[int, str] = {}
        stack = [self._mcap_records(data)]
        while stack:
            try:
                op, body, whole = next(stack[-1])
            except StopIteration:
                stack.pop()
                continue
            except ValueError as exc:
                self.damage = str(exc)
                return
            try:
                if op == _OP_CHUNK:
                    stack.append(self._chunk_records(body, whole))
                elif not whole:
                    return
                elif op == _OP_SCHEMA:
                    (sid,) = _U16.unpack_from(body, 0)
                    name, _ = _string(body, 2)
                    schemas[sid] = name
                elif op == _OP_CHANNEL:
                    (cid, sid) = struct.unpack_from("<HH", body, 0)
                    topic, _ = _string(body, 4)
                    key = (index, cid)
                    if key not in self._channels:
                        self._channels[key] = SimpleNamespace(
                            topic=topic, msgtype=schemas.get(sid, ""), msgcount=0
                        )
                elif op == _OP_MESSAGE:
                    cid, _, log_time, _ = _MSG_HEAD.unpack_from(body, 0)
                    conn = self._channels.get((index, cid))
                    if conn is not None:
                        yield conn, log_time, bytes(body[_MSG_HEAD.size :])
            except (ValueError, struct.error) as exc:
                self.damage = f"a damaged record ({exc})"
                return

    def _walk_db3(self, index: int, path: Path) -> Iterator[tuple[SimpleNamespace, int, bytes]]:
        try:
            db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            topics = db.execute("SELECT id, name, type FROM topics").fetchall()
            for tid, name, msgtype in topics:
                self._channels.setdefault(
                    (index, tid), SimpleNamespace(topic=name, msgtype=msgtype, msgcount=0)
                )
            rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
            for tid, stamp, raw in rows:
                conn = self._channels.get((index, tid))
                if conn is not None:
                    yield conn, int(stamp), bytes(raw)
        except sqlite3.DatabaseError as exc:
            self.damage = f"the database is damaged ({exc})"

    def _walk(self) -> Iterator[tuple[SimpleNamespace, int, bytes]]:
        for i, path in enumerate(self._mcap):
            yield from self._walk_mcap(i, path)
        for i, path in enumerate(self._db3):
            yield from self._walk_db3(len(self._mcap) + i, path)

    # --------------------------------------------------------- interface

    def contents(self) -> BagContents:
        start = end = None
        for conn, stamp, _ in self._walk():
            conn.msgcount += 1
            start = stamp if start is None else min(start, stamp)
            end = stamp if end is None else max(end, stamp)
        topics, problems = legdrop_topics(self.path, self._channels.values())
        return BagContents(self.path, topics, problems, start or 0, end or 0)

    def messages(self, topics: list[BagTopic]) -> Iterator[tuple[BagTopic, int, bytes]]:
        by_conn = {id(t.connection): t for t in topics}
        self.damage = None
        for conn, stamp, raw in self._walk():
            topic = by_conn.get(id(conn))
            if topic is not None:
                yield topic, stamp, raw

    def runs(self, topics: list[BagTopic]) -> Iterator[MessageRun]:
        """:meth:`messages` in runs, as :meth:`BagReader.runs` gives them."""
        yield from message_runs(self.messages(topics), topics)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._store.deserialize_cdr(raw, msgtype)
